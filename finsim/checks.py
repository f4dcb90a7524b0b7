"""Input checks shared by the configuration dataclasses of finsim and controllers."""

from __future__ import annotations

import dataclasses
import math


def check_number_fields(obj, positive: bool = False, names=None) -> None:
    """Every (or each named) field of dataclass ``obj`` is a finite number, ``>= 0``.

    With ``positive=True`` the fields must be ``> 0``.

    Raises:
      ValueError: ``"<Class>.<field> = <value>: must be a finite number >= 0"`` (or
        ``> 0``) for the first field that is not.
    """
    bound = "> 0" if positive else ">= 0"
    for name in names or [f.name for f in dataclasses.fields(obj)]:
        v = getattr(obj, name)
        ok = (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
              and (v > 0 if positive else v >= 0))
        if not ok:
            raise ValueError(f"{type(obj).__name__}.{name} = {v!r}: must be a finite number {bound}")
