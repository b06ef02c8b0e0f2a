"""The pickle-free policy format: ``<name>.npz`` weights plus a ``<name>.policy.json`` spec.

Nothing in it runs code when read: the weights are loaded with ``np.load(allow_pickle=False)``
and the spec is plain JSON (format :data:`FORMAT`): observation and action spaces, the
observation layout, the network's layers and output head (clip / squash / argmax), the action
to tension mapping, discrete levels, ``dt`` and the task config. Both files are listed with their
sha256 under ``export`` in a policy manifest entry, with the same network as an ONNX graph
(:mod:`cdpr_ros.policy.onnx_format`, run by onnxruntime when a node asks for it)::

    "export": {"spec": "trpo.policy.json", "spec_sha256": "...",
               "weights": "trpo.npz", "weights_sha256": "...",
               "onnx": "trpo.onnx", "onnx_sha256": "..."}

Trust: a file is loaded only when it is listed, with matching sha256, in the package's
``policies/manifest.json`` or in one trusted manifest named by the caller (a node's read-only
parameter). A name is looked up in those manifests (one listed in both is refused as
ambiguous); a path must be one of their listed files. A
manifest beside a file does not make it trusted, and an SB3 zip is never loaded here. Each file
is read once: the bytes hashed are the bytes parsed.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_ros.control.network import NetworkError, PolicyNetwork
from cdpr_ros.paths import policies_dir
from cdpr_ros.rl.manifest import MANIFEST, PolicyError, read_manifest
from cdpr_ros.rl.task import TaskConfig

FORMAT = "cdpr_ros.policy/1"
SPEC_SUFFIX = ".policy.json"
ONNX_SUFFIX = ".onnx"
RUNTIMES = ("numpy", "onnxruntime")
"""How a loaded policy's network runs: numpy on the weights file, or onnxruntime on the ONNX
file; both are listed with their sha256, neither imports torch or SB3."""
MAX_FILE_BYTES = 64 << 20  # a shipped policy is < 1 MB; refuse to read anything absurd


@dataclass(frozen=True)
class PolicyFile:
    """A loaded, verified export: what :class:`~cdpr_ros.policy.controller.PolicyController`
    needs, nothing unpickled."""

    name: str
    network: PolicyNetwork
    config: TaskConfig
    spec: dict[str, Any]
    spec_path: Path
    manifest: Path


def observation_layout(config: TaskConfig) -> list[str]:
    """The observation's slots in order, as the task builds it (3 values each, dt 1)."""
    if config.base != "none":
        from cdpr_ros.rl.residual_task import RESIDUAL_LAYOUT

        return RESIDUAL_LAYOUT + (["dt"] if config.dt_obs else [])
    target = "target" if config.target_error_gain is None else "target_error_scaled"
    layout = ["position", "velocity_clipped", target]
    if config.target_velocity_obs:
        layout.append("target_velocity_clipped")
    if config.dt_obs:
        layout.append("dt")
    return layout


# ------------------------------------------------------------------------------ writing
def _write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """An ``.npz`` with fixed zip timestamps, so the same weights give the same sha256."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_STORED) as zf:
        for key, array in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            with zf.open(info, "w") as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(array), allow_pickle=False)


def policy_spec(name: str, network: PolicyNetwork, entry: Mapping[str, Any],
                weights: str) -> dict[str, Any]:
    """The JSON spec of ``network`` for the manifest ``entry`` it was exported from."""
    config = TaskConfig(**entry["env"])
    mapping = ("linear onto [tension_min, tension_max]" if config.base == "none" else
               f"{config.base} tensions for its acceleration + residual_gain(dt) * action "
               f"(m/s^2: residual_accel, times (residual_dt_ref / dt)^2 above residual_dt_ref)")
    action: dict[str, Any] = {"type": config.action_type, "head": network.head,
                              "to_tensions": mapping}
    if network.discrete is not None:
        action.update(nvec=network.discrete.tolist(), levels=config.discrete_levels)
    else:
        action.update(low=network.low.tolist(), high=network.high.tolist(),
                      clip=[-1.0, 1.0])
    spec: dict[str, Any] = {
        "format": FORMAT,
        "name": name,
        "algo": entry["algo"],
        "source": {"file": entry["file"], "sha256": entry["sha256"]},
        "weights": weights,
        "layers": [{"weight": f"w{i}", "bias": f"b{i}", "activation": act}
                   for i, act in enumerate(network.activations)],
        "observation_space": entry["observation_space"],
        "action_space": entry["action_space"],
        "observation": {"dim": config.obs_dim, "layout": observation_layout(config)},
        "action": action,
        "dt": config.dt,
        "env": {k: v for k, v in asdict(config).items() if k != "realism"},
        "robot": entry.get("robot", {}),
    }
    if entry.get("base") is not None:
        spec["base"] = entry["base"]
    return spec


def write_policy_files(directory: Path, name: str, network: PolicyNetwork,
                       entry: Mapping[str, Any]) -> dict[str, str]:
    """Write ``<name>.npz``, ``<name>.policy.json`` and ``<name>.onnx`` (the same network as an
    ONNX graph, :mod:`cdpr_ros.policy.onnx_format`); return the manifest's ``export``."""
    from cdpr_ros.policy.onnx_format import network_to_onnx

    weights = f"{name}.npz"
    arrays: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(network.layers):
        arrays[f"w{i}"], arrays[f"b{i}"] = w, b
    _write_npz(directory / weights, arrays)
    spec = policy_spec(name, network, entry, weights)
    spec_file = f"{name}{SPEC_SUFFIX}"
    (directory / spec_file).write_text(json.dumps(spec, indent=2, sort_keys=True) + "\n")
    graph = f"{name}{ONNX_SUFFIX}"
    (directory / graph).write_bytes(network_to_onnx(network, name))
    return {"spec": spec_file, "spec_sha256": _sha256((directory / spec_file).read_bytes()),
            "weights": weights, "weights_sha256": _sha256((directory / weights).read_bytes()),
            "onnx": graph, "onnx_sha256": _sha256((directory / graph).read_bytes())}


# ------------------------------------------------------------------------------ trust
def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def manifest_path(trusted: Path | str | None) -> Path | None:
    """The trusted manifest file named by ``trusted`` (a manifest.json or its folder)."""
    if trusted is None or str(trusted) == "":
        return None
    path = Path(trusted)
    path = path / MANIFEST if path.is_dir() else path
    if not path.is_file():
        raise PolicyError(f"trusted manifest {path} not found")
    return path


def trusted_manifests(trusted: Path | str | None = None) -> list[Path]:
    """The manifests whose listed files may be loaded: the package's, then ``trusted``."""
    out = [policies_dir() / MANIFEST]
    extra = manifest_path(trusted)
    if extra is not None and extra.resolve() != out[0].resolve():
        out.append(extra)
    return out


def _policies(manifest: Path) -> dict[str, Any]:
    if not manifest.is_file():
        return {}
    if manifest.name != MANIFEST:  # read_manifest takes the folder
        data = _read_json(manifest.read_bytes(), f"policy manifest {manifest}")
        if not isinstance(data, dict) or not isinstance(data.get("policies"), dict):
            raise PolicyError(f"policy manifest {manifest} has no 'policies' mapping")
        return data["policies"]
    return read_manifest(manifest.parent)["policies"]


def _export(entry: Mapping[str, Any]) -> Mapping[str, Any] | None:
    export = entry.get("export")
    return export if isinstance(export, Mapping) else None


def resolve_policy_file(name_or_path: str, manifests: list[Path]) -> tuple[Path, str, dict]:
    """(manifest, name, entry) of a manifest name or of a listed export file's path."""
    where = " or ".join(str(m) for m in manifests)
    text = str(name_or_path)
    if text.endswith(".zip"):
        raise PolicyError(f"{text}: an SB3 zip unpickles code when loaded and is never loaded "
                          f"by a node (it is for training and offline evaluation); give a "
                          f"policy name or an exported {SPEC_SUFFIX} listed in {where}")
    if "/" in text or text.endswith((SPEC_SUFFIX, ".npz", ".json", ONNX_SUFFIX)):
        target = Path(text).resolve()
        for manifest in manifests:
            for name, entry in _policies(manifest).items():
                export = _export(entry)
                if export is None:
                    continue
                listed = {(manifest.parent / str(export.get(k, ""))).resolve()
                          for k in ("spec", "weights", "onnx") if export.get(k)}
                if target in listed:
                    return manifest, name, dict(entry)
        raise PolicyError(f"{text} is not listed in {where}: only files listed there (with "
                          f"their sha256) are loaded; a manifest beside a file does not make "
                          f"it trusted")
    known: set[str] = set()
    found: list[tuple[Path, dict]] = []
    for manifest in manifests:
        policies = _policies(manifest)
        if text in policies:
            found.append((manifest, dict(policies[text])))
        known.update(policies)
    if not found:
        raise PolicyError(f"no policy named {text!r} in {where} "
                          f"(known: {', '.join(sorted(known)) or 'none'})")
    if len(found) > 1:
        raise PolicyError(f"policy {text!r} is listed in both {found[0][0]} and "
                          f"{found[1][0]}; give its file's path")
    manifest, entry = found[0]
    if _export(entry) is None:
        raise PolicyError(f"policy {text!r} in {manifest} has no pickle-free export "
                          f"(run: cdpr-train export {text})")
    return manifest, text, entry


def _read_listed(manifest: Path, export: Mapping[str, Any], key: str) -> tuple[Path, bytes]:
    """The bytes of the export's ``key`` file, checked against its listed sha256."""
    name = export.get(key)
    if not isinstance(name, str) or not name or Path(name).name != name:
        raise PolicyError(f"{manifest}: export {key} must be a file name beside the "
                          f"manifest, got {name!r}")
    path = manifest.parent / name
    if not path.is_file():
        raise PolicyError(f"file {path} is missing")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise PolicyError(f"{path} is {path.stat().st_size} bytes, over {MAX_FILE_BYTES}")
    data = path.read_bytes()
    digest, want = _sha256(data), export.get(f"{key}_sha256")
    if digest != want:
        raise PolicyError(f"sha256 of {path} is {digest}, {manifest} says {want}")
    return path, data


def _read_json(data: bytes, what: str) -> Any:
    try:
        return json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise PolicyError(f"{what} is not valid JSON: {exc}") from exc


def _read_npz(data: bytes, path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {key: npz[key] for key in npz.files}
    except Exception as exc:  # BadZipFile, ValueError (pickled object arrays), OSError, ...
        raise PolicyError(f"cannot read weights {path}: {exc}") from exc


def network_from_spec(spec: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> PolicyNetwork:
    """The network a spec describes, from the weights file's arrays (NetworkError if wrong)."""
    layers, activations = [], []
    for i, layer in enumerate(spec.get("layers") or []):
        try:
            layers.append((arrays[layer["weight"]], arrays[layer["bias"]]))
        except (KeyError, TypeError) as exc:
            raise NetworkError(f"layer {i}: {exc} not in the weights") from exc
        activations.append(layer.get("activation"))
    action = spec.get("action") or {}
    head = action.get("head")
    if head == "argmax":
        return PolicyNetwork(layers, activations, head, nvec=np.asarray(action.get("nvec")))
    return PolicyNetwork(layers, activations, str(head), low=np.asarray(action.get("low")),
                         high=np.asarray(action.get("high")))


def _check_spec(spec: Any, entry: Mapping[str, Any], network: PolicyNetwork,
                config: TaskConfig) -> str | None:
    """Why the spec does not describe the listed policy, or None."""
    for key in ("observation_space", "action_space"):
        if spec.get(key) != entry.get(key):
            return f"its {key} does not match the manifest entry"
    if spec.get("observation", {}).get("layout") != observation_layout(config):
        return "its observation layout does not match its task config"
    if network.input_dim != config.obs_dim:
        return f"the network takes {network.input_dim} inputs, the task gives {config.obs_dim}"
    space = entry.get("action_space", {})
    if space.get("type") == "MultiDiscrete":
        if network.discrete is None or network.discrete.tolist() != space.get("nvec"):
            return "its discrete levels do not match the action space"
        if config.action_type != "discrete" or set(space["nvec"]) != {config.discrete_levels}:
            return "its discrete levels do not match its task config"
    elif (network.discrete is not None or network.low.tolist() != space.get("low")
          or network.high.tolist() != space.get("high")):
        return "its action bounds do not match the action space"
    if spec.get("base") != entry.get("base"):
        return "its base controller does not match the manifest entry"
    if config.base != "none" and spec.get("base") is None:
        return f"its task runs on a {config.base} base but it describes none"
    if spec.get("dt") != config.dt:
        return f"its dt {spec.get('dt')} is not its task config's {config.dt}"
    return None


def load_policy_file(name_or_path: str, trusted: Path | str | None = None,
                     runtime: str = "numpy") -> PolicyFile:
    """Resolve, verify (sha256 of every file read, spec against the manifest) and load a
    policy; ``runtime`` (:data:`RUNTIMES`) ``onnxruntime`` runs it from its ONNX file."""
    if runtime not in RUNTIMES:
        raise PolicyError(f"runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    manifest, name, entry = resolve_policy_file(name_or_path, trusted_manifests(trusted))
    export = _export(entry) or {}
    spec_path, spec_bytes = _read_listed(manifest, export, "spec")
    weights_path, weights_bytes = _read_listed(manifest, export, "weights")
    spec = _read_json(spec_bytes, f"policy spec {spec_path}")
    if not isinstance(spec, dict) or spec.get("format") != FORMAT:
        raise PolicyError(f"{spec_path} is not a {FORMAT} spec")
    if spec.get("weights") != export.get("weights"):
        raise PolicyError(f"{spec_path} names weights {spec.get('weights')!r}, {manifest} "
                          f"lists {export.get('weights')!r}")
    try:
        config = TaskConfig(**spec.get("env", {}))
    except (TypeError, ValueError) as exc:
        raise PolicyError(f"{spec_path}: bad task config: {exc}") from exc
    try:
        network = network_from_spec(spec, _read_npz(weights_bytes, weights_path))
    except NetworkError as exc:
        raise PolicyError(f"{weights_path} does not fit {spec_path}: {exc}") from exc
    reason = _check_spec(spec, entry, network, config)
    if reason is not None:
        raise PolicyError(f"{spec_path}: {reason}")
    if runtime == "onnxruntime":
        if not export.get("onnx"):
            raise PolicyError(f"policy {name!r} in {manifest} has no ONNX export (run: "
                              f"cdpr-train export {name})")
        from cdpr_ros.policy.onnx_format import OnnxNetwork

        graph_path, graph = _read_listed(manifest, export, "onnx")
        network = OnnxNetwork(network, graph, str(graph_path))
    return PolicyFile(name, network, config, spec, spec_path, manifest)
