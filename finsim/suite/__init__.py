"""finsim as a dm_control suite: ``finsim.suite.load("uuv", "reach")``.

Step of the data flow: the whole loop, for a policy that replaces the PID and the
inverse model. The one domain, ``uuv`` (:mod:`finsim.suite.uuv`), follows dm_control's
suite: ``load`` returns a ``dm_control.rl.control.Environment(physics, task)`` whose task
owns reward, observation and episode logic and whose physics owns the named accessors.

>>> from finsim import suite
>>> env = suite.load("uuv", "reach", task_kwargs={"random": 0, "episode_cycles": 3})
>>> time_step = env.reset()
>>> sorted(time_step.observation)[:2]
['estimate_position_m', 'estimate_velocity_m_s']

``dm_control.viewer.launch(env)`` opens it where a display exists.
"""

from __future__ import annotations

from finsim.suite import uuv

_DOMAINS = {uuv.DOMAIN: uuv}
ALL_TASKS = tuple((d, t) for d, module in _DOMAINS.items() for t in module.TASKS)


def load(domain_name: str, task_name: str, task_kwargs: dict | None = None,
         environment_kwargs: dict | None = None):
    """A ``dm_control.rl.control.Environment`` of ``domain_name``'s ``task_name``.

    Args:
      domain_name: ``"uuv"``.
      task_name: ``"reach"`` (gait actions) or ``"thrust"`` (thrust requests).
      task_kwargs: fields of :class:`finsim.suite.uuv.TaskConfig`, plus ``random`` (a seed
        or ``np.random.RandomState``) and ``forward_model``.
      environment_kwargs: keyword arguments of ``control.Environment`` (e.g.
        ``flat_observation``); not its time limit or sub-steps (one step is one cycle).

    Raises:
      ValueError: unknown domain or task (the message lists them), or a bad keyword.
    """
    if domain_name not in _DOMAINS:
        raise ValueError(f"domain_name = {domain_name!r}: unknown; choose from {list(_DOMAINS)}")
    module = _DOMAINS[domain_name]
    if task_name not in module.TASKS:
        raise ValueError(f"task_name = {task_name!r}: unknown for domain {domain_name!r}; "
                         f"choose from {list(module.TASKS)}")
    return getattr(module, task_name)(task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)
