"""A policy's network as an ONNX graph, run by onnxruntime: the third way to run a policy.

:func:`network_to_onnx` writes the graph of a :class:`~cdpr_ros.control.network.PolicyNetwork`
(MatMul + Add per layer, tanh / ReLU) with the output head that ``predict(deterministic=True)``
applies: ``clip`` to the Box as ``Min(Max(x, low), high)`` (what ``np.clip`` does), ``squash``
as ``low + 0.5 (x + 1) (high - low)``, then kept in the Box, ``argmax`` per action of a
MultiDiscrete space (Split, ArgMax, Concat; int64 levels). Input ``obs`` (batch, observation)
float32, output ``action`` (batch, actions) float32 or int64; the batch is dynamic. The graph
computes in float64 on the float32 weights (Cast in and out): a float32 product differs from the
exact one by its summation order, so the float64 graph is within the float32 rounding of any
float32 implementation (SB3's torch, the numpy export) rather than adding its own. The bytes
are serialised deterministically, so the same weights give the same sha256.

:class:`OnnxNetwork` is a :class:`PolicyNetwork` whose forward pass is one onnxruntime session
(one thread: a control loop runs one observation at a time). It keeps the numpy layers it was
checked against (the spec checks of :mod:`cdpr_ros.policy.file_format` read them) and refuses
a graph whose outputs differ from them. Neither path imports torch or SB3.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdpr_ros.control.network import PolicyNetwork
from cdpr_ros.rl.manifest import PolicyError

OPSET = 17
IR_VERSION = 8  # what onnxruntime >= 1.10 reads
INPUT, OUTPUT = "obs", "action"
AGREEMENT = 1e-4
"""Largest difference from the numpy network accepted when an ONNX file is loaded (float32
products summed in another order differ by ~1e-7 on the 64-wide networks, ~1e-5 on TD3's)."""


def network_to_onnx(network: PolicyNetwork, name: str) -> bytes:
    """The ONNX model (serialised) of ``network`` with its head (module docstring)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    nodes: list[Any] = []
    inits: list[Any] = []

    def const(value: np.ndarray, label: str) -> str:
        inits.append(numpy_helper.from_array(value, label))
        return label

    nodes.append(helper.make_node("Cast", [INPUT], ["obs64"], to=TensorProto.DOUBLE))
    x = "obs64"
    for i, ((w, b), act) in enumerate(zip(network.layers, network.activations, strict=True)):
        nodes.append(helper.make_node("MatMul", [x, const(w.astype(np.float64), f"w{i}")],
                                      [f"matmul{i}"]))
        nodes.append(helper.make_node("Add", [f"matmul{i}", const(b.astype(np.float64), f"b{i}")],
                                      [f"layer{i}"]))
        x = f"layer{i}"
        if act is not None:
            op = {"tanh": "Tanh", "relu": "Relu"}[act]
            nodes.append(helper.make_node(op, [x], [f"{act}{i}"]))
            x = f"{act}{i}"
    if network.discrete is not None:
        sizes = network.discrete.astype(np.int64)
        parts = [f"logits{j}" for j in range(len(sizes))]
        nodes.append(helper.make_node("Split", [x, const(sizes, "split")], parts, axis=-1))
        levels = [f"level{j}" for j in range(len(sizes))]
        nodes += [helper.make_node("ArgMax", [p], [lv], axis=-1, keepdims=1)
                  for p, lv in zip(parts, levels, strict=True)]
        nodes.append(helper.make_node("Concat", levels, [OUTPUT], axis=-1))
        out_type, width = TensorProto.INT64, len(sizes)
    else:
        low, high = network.low.astype(np.float64), network.high.astype(np.float64)
        if network.squash:
            nodes += [
                helper.make_node("Add", [x, const(np.ones(1), "one")], ["shifted"]),
                helper.make_node("Mul", [const(np.full(1, 0.5), "half"), "shifted"],
                                 ["halved"]),
                helper.make_node("Mul", ["halved", const(high - low, "span")], ["scaled"]),
                helper.make_node("Add", [const(low, "low"), "scaled"], ["squashed"])]
            x = "squashed"  # then kept in the Box, as a saturated tanh may round past 1
        nodes += [
            helper.make_node("Max", [x, const(low, "low") if not network.squash else "low"],
                             ["above_low"]),
            helper.make_node("Min", ["above_low", const(high, "high")], ["action64"]),
            helper.make_node("Cast", ["action64"], [OUTPUT], to=TensorProto.FLOAT)]
        out_type, width = TensorProto.FLOAT, network.action_dim
    graph = helper.make_graph(
        nodes, name,
        [helper.make_tensor_value_info(INPUT, TensorProto.FLOAT, ["batch", network.input_dim])],
        [helper.make_tensor_value_info(OUTPUT, out_type, ["batch", width])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="cdpr_ros", ir_version=IR_VERSION)
    onnx.checker.check_model(model)
    return bytes(model.SerializeToString(deterministic=True))


class OnnxNetwork(PolicyNetwork):
    """``reference``'s interface, its forward pass run by onnxruntime on ``data``."""

    def __init__(self, reference: PolicyNetwork, data: bytes, what: str = "ONNX model") -> None:
        super().__init__(reference.layers, reference.activations, reference.head,
                         low=None if reference.discrete is not None else reference.low,
                         high=None if reference.discrete is not None else reference.high,
                         nvec=reference.discrete)
        try:
            import onnxruntime as ort

            options = ort.SessionOptions()
            options.intra_op_num_threads = 1
            options.inter_op_num_threads = 1
            self.session = ort.InferenceSession(data, sess_options=options,
                                                providers=["CPUExecutionProvider"])
        except ImportError as exc:
            raise PolicyError(f"{what}: onnxruntime is not installed ({exc})") from exc
        except Exception as exc:  # onnxruntime raises its own kinds on a bad graph
            raise PolicyError(f"{what} cannot be loaded by onnxruntime: "
                              f"{' '.join(str(exc).split())}") from exc
        inputs = [(i.name, i.shape) for i in self.session.get_inputs()]
        if len(inputs) != 1 or inputs[0][0] != INPUT or inputs[0][1][-1] != self.input_dim:
            raise PolicyError(f"{what} takes {inputs}, not one '{INPUT}' of "
                              f"{self.input_dim} values")
        probe = np.random.default_rng(0).uniform(-1.0, 1.0, (64, self.input_dim))
        probe = probe.astype(np.float32)
        want, got = reference(probe), self(probe)
        if got.shape != want.shape or not np.allclose(got, want, rtol=0, atol=AGREEMENT):
            raise PolicyError(f"{what} does not compute the policy its weights file holds")

    def single(self, obs: np.ndarray, clip: bool = True) -> np.ndarray:
        return self(obs)  # onnxruntime's session: no buffers of ours to keep (always clipped)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        out = self.session.run(None, {INPUT: x[None] if single else x})[0]
        return out[0] if single else out
