"""Start-up hook of Pythons run by objnav's offline AI2-THOR mode (this folder is first on PYTHONPATH):
`ai2thor.controller.Controller` becomes the embedded controller when OBJNAV_THOR_DATASET is set.
A sitecustomize further down the path is run after it, as it would have been."""

import importlib.machinery
import importlib.util
import os
import sys

_here = os.path.dirname(os.path.abspath(__file__))
if "OBJNAV_THOR_DATASET" in os.environ:
    from objnav_data.sim.offline_thor import install_from_environment

    install_from_environment()
_next = importlib.machinery.PathFinder.find_spec(
    "sitecustomize", [p for p in sys.path if os.path.abspath(p or ".") != _here])
if _next is not None and _next.loader is not None:
    _module = importlib.util.module_from_spec(_next)
    _next.loader.exec_module(_module)
