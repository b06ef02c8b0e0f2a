"""Trained policies as controllers: the runtime (:mod:`~cdpr_ros.policy.controller`), the
pickle-free file format and its trust rules (:mod:`~cdpr_ros.policy.file_format`), export
from SB3 zips (:mod:`~cdpr_ros.policy.export`) and residual policies on the model-based
controller (:mod:`~cdpr_ros.policy.residual`), a controller of either kind from a network,
zip or export (:mod:`~cdpr_ros.policy.factory`). Above both :mod:`cdpr_ros.control` (the
controllers and the numpy network) and :mod:`cdpr_ros.rl` (tasks, manifest, training)."""
