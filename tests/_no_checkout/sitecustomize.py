"""Put this folder on PYTHONPATH to run an installed cdpr_ros with the checkout out of reach.

Python imports ``sitecustomize`` after the venv's ``.pth`` files ran, so the editable install's
finder (``__editable___cdpr_ros_*_finder``, which maps ``cdpr_ros``/``sim_node`` back to the
checkout) is already on ``sys.meta_path``: this drops it, its path hook, and ``CDPR_CHECKOUT``
itself (the folder ``cdpr_ros/`` and ``sim_node/`` sit in) from ``sys.path``. Where
``CDPR_IMPORT_LOG`` is set, it writes ``{module: __file__}`` of every imported
``cdpr_ros``/``sim_node`` module to ``$CDPR_IMPORT_LOG.<pid>.json`` at exit, for the test.
"""

import atexit
import json
import os
import sys

_CHECKOUT = os.path.realpath(os.environ["CDPR_CHECKOUT"])
_LOG = os.environ.get("CDPR_IMPORT_LOG", "")


def _is_checkout(entry: str) -> bool:
    return os.path.realpath(entry or os.getcwd()) == _CHECKOUT


sys.meta_path[:] = [f for f in sys.meta_path
                    if not getattr(f, "__module__", "").startswith("__editable__")]
sys.path_hooks[:] = [h for h in sys.path_hooks
                     if not getattr(h, "__module__", "").startswith("__editable__")]
sys.path[:] = [p for p in sys.path if "__editable__" not in p and not _is_checkout(p)]
sys.path_importer_cache.clear()


def _write_log() -> None:
    mods = {name: getattr(mod, "__file__", None) for name, mod in list(sys.modules.items())
            if name.split(".")[0] in ("cdpr_ros", "sim_node")}
    with open(f"{_LOG}.{os.getpid()}.json", "w", encoding="utf-8") as f:
        json.dump({"argv": sys.argv, "modules": mods}, f)


if _LOG:
    atexit.register(_write_log)
