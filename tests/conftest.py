"""Test-session setup: fix MuJoCo's GL backend before any test imports dm_control.

See :mod:`finsim.glbackend`: OSMesa when Debian's libosmesa6 is present (CI installs
it), else EGL, else rendering disabled; a value the user set wins.
"""

from finsim.glbackend import set_default_backend

set_default_backend()
