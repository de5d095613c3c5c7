"""Not the package: the root of a tirelay source checkout.

Python imports this file only when the folder that holds the checkout is on sys.path and
the checkout itself is named `tirelay` (a script run from that folder). Without it, Python
would take the checkout for an empty namespace package and shadow the installed tirelay
(`cannot import name 'RelayConfig' from 'tirelay' (unknown location)`). It hands over to
the real package in ./tirelay, with ./kernels and ./train as `tirelay.kernels` and
`tirelay.train`, as the install maps them.
"""

import os as _os

_root = _os.path.dirname(_os.path.abspath(__file__))
__path__ = [_os.path.join(_root, "tirelay"), _root]
__file__ = _os.path.join(_root, "tirelay", "__init__.py")
with open(__file__) as _f:
    exec(compile(_f.read(), __file__, "exec"))
del _f, _root, _os
