"""Inverse model: thrust request, current gait and weights -> next gait.

Step of the data flow: PID -> thrust request -> **inverse model** -> next gait.

``make_searcher(name, forward_model, **options)`` builds a searcher whose
``search(target_thrust_n, current_gait, w_t, w_k, w_e=0.0, rng=None)`` returns a
:class:`SearchResult`. Names:

=============== =================================================================
``mc``          Monte Carlo, 50 samples in a ball (paper)         (monte_carlo.py)
``hjps``        Hooke-Jeeves pattern search (paper)               (pattern.py)
``gps``         the paper's GPS: HJPS + search upon failure        (pattern.py)
``map``         finsim's own: thrust-map warm starts + batched multi-start pattern
                search                                            (thrust_map.py)
``nelder-mead`` SciPy Nelder-Mead peer                            (peers.py)
``powell``      SciPy Powell peer                                 (peers.py)
``pymoo-ps``    pymoo PatternSearch peer (extra ``peers``)        (peers.py)
=============== =================================================================

The forward model is any object with ``mean_thrust_n(gaits (n, 4)) -> (n,)`` (and
``mean_power_w`` for ``w_e > 0``). Design and choices: ``docs/inverse.md``.
"""

from __future__ import annotations

import inspect

from finsim.controllers.inverse.base import Searcher
from finsim.controllers.inverse.loss import MAX_TARGET_N, ForwardModelError, Objective, SearchResult
from finsim.controllers.inverse.monte_carlo import MonteCarloSearcher
from finsim.controllers.inverse.pattern import GeneralizedPatternSearcher, PatternSearcher
from finsim.controllers.inverse.peers import PymooPatternSearcher, ScipySearcher
from finsim.controllers.inverse.thrust_map import ThrustMapSearcher

PAPER_SEARCHERS = ("mc", "hjps", "gps")
OWN_SEARCHERS = ("map",)
PEER_SEARCHERS = ("nelder-mead", "powell", "pymoo-ps")
SEARCHERS = PAPER_SEARCHERS + OWN_SEARCHERS + PEER_SEARCHERS


def make_searcher(name: str, forward_model, **options) -> Searcher:
    """Build the searcher ``name`` on ``forward_model`` with keyword ``options``.

    Raises:
      ValueError: unknown name (the message lists the names) or a bad option (named).
    """
    allowed = option_names(name)
    cls, fixed = _CLASSES[name]
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ValueError(f"{name}: unknown option(s) {', '.join(unknown)}; "
                         f"allowed: {', '.join(sorted(allowed))}")
    return cls(forward_model, **fixed, **options)


def option_names(name: str) -> set[str]:
    """The keyword options ``make_searcher(name, ...)`` accepts.

    Raises:
      ValueError: unknown name (the message lists the names).
    """
    if name not in _CLASSES:
        raise ValueError(f"unknown searcher {name!r}; choose from {', '.join(SEARCHERS)}")
    cls, _ = _CLASSES[name]
    allowed = set()
    for c in cls.__mro__:
        if "__init__" in vars(c):
            allowed |= set(inspect.signature(c.__init__).parameters)
    return allowed - {"self", "forward_model", "common", "method", "args", "kwargs"}


def boolean_options(name: str) -> set[str]:
    """The options of ``make_searcher(name, ...)`` that take True / False (their annotation
    says ``bool``), e.g. ``speculative_poll`` and ``kernel`` of the pattern searches.

    Raises:
      ValueError: unknown name.
    """
    option_names(name)  # raises for an unknown name
    cls, _ = _CLASSES[name]
    out = set()
    for c in cls.__mro__:
        if "__init__" in vars(c):
            for key, par in inspect.signature(c.__init__).parameters.items():
                if "bool" in str(par.annotation):
                    out.add(key)
    return out


# name -> (class, the keyword arguments the name fixes)
_CLASSES = {"mc": (MonteCarloSearcher, {}), "hjps": (PatternSearcher, {}),
            "gps": (GeneralizedPatternSearcher, {}), "map": (ThrustMapSearcher, {}),
            "nelder-mead": (ScipySearcher, {"method": "Nelder-Mead"}),
            "powell": (ScipySearcher, {"method": "Powell"}),
            "pymoo-ps": (PymooPatternSearcher, {})}


__all__ = ["make_searcher", "option_names", "boolean_options", "ForwardModelError", "SearchResult", "Objective", "Searcher",
           "SEARCHERS",
           "PAPER_SEARCHERS", "OWN_SEARCHERS", "PEER_SEARCHERS", "MAX_TARGET_N"]
