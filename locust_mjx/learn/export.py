"""Export an exported policy's deterministic actor, with its observation normaliser, as ONNX for
an onboard controller (docs/robustness.md, "Onboard export").

    python -m locust_mjx.learn.export results/gpu_fast_c51_s1_h200/policy --onnx policy.onnx

The graph maps ``obs`` (float32, [batch, 62], the layout of docs/env.md) to ``action`` (float32,
[batch, 9] in [-1, 1], actuator order of docs/robot.md): normalise and clip at +-10, the MLP
with swish between its Dense layers, the mean half of the last layer, tanh. It is built from the
policy's parameters with the onnx package's helpers (standard operators only, opset 17), so any
ONNX runtime runs it. Needs the ``export`` extra (``pip install -e ".[export]"``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
import tyro

from locust_mjx.core.cli_help import run_command
from locust_mjx.learn.policy import FORMAT, Policy, PolicyError

OPSET = 17


def actor_layers(policy: Policy) -> list[tuple[np.ndarray, np.ndarray]]:
    """(kernel, bias) of the actor's Dense layers in order, the last one cut to the mean half."""
    mlp = policy.params["actor"]["params"]["MLP_0"]
    names = sorted(mlp, key=lambda name: int(name.split("_")[1]))
    if any(not name.startswith("Dense_") for name in names):
        raise PolicyError(f"{policy.directory}: the actor has layers other than Dense ({names}); "
                          "this exporter writes the plain MLP only")
    layers = [(np.asarray(mlp[n]["kernel"], np.float32), np.asarray(mlp[n]["bias"], np.float32))
              for n in names]
    kernel, bias = layers[-1]
    n_act = policy.net.action_size
    layers[-1] = (kernel[:, :n_act], bias[:n_act])
    return layers


def to_onnx(policy: Policy):
    """The ONNX model of ``policy``'s deterministic action."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    def const(name, array):
        return numpy_helper.from_array(np.asarray(array, np.float32), name)

    mean = np.asarray(policy.params["obs_mean"], np.float32)
    std = np.sqrt(np.asarray(policy.params["obs_var"], np.float32) + 1e-6)
    inits = [const("obs_mean", mean), const("obs_std", std), const("clip_lo", -10.0),
             const("clip_hi", 10.0)]
    nodes = [helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
             helper.make_node("Div", ["centred", "obs_std"], ["scaled"]),
             helper.make_node("Clip", ["scaled", "clip_lo", "clip_hi"], ["x0"])]
    layers = actor_layers(policy)
    x = "x0"
    for i, (kernel, bias) in enumerate(layers):
        inits += [const(f"W{i}", kernel), const(f"b{i}", bias)]
        nodes += [helper.make_node("MatMul", [x, f"W{i}"], [f"m{i}"]),
                  helper.make_node("Add", [f"m{i}", f"b{i}"], [f"a{i}"])]
        if i < len(layers) - 1:  # swish(x) = x * sigmoid(x)
            nodes += [helper.make_node("Sigmoid", [f"a{i}"], [f"s{i}"]),
                      helper.make_node("Mul", [f"a{i}", f"s{i}"], [f"x{i + 1}"])]
            x = f"x{i + 1}"
    nodes.append(helper.make_node("Tanh", [f"a{len(layers) - 1}"], ["action"]))
    graph = helper.make_graph(
        nodes, "locust_mjx_actor",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", policy.net.obs_size])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT,
                                       ["batch", policy.net.action_size])], inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="locust-mjx")
    model.doc_string = (f"locust-mjx policy {policy.directory}: obs [batch, {policy.net.obs_size}]"
                        f" -> action [batch, {policy.net.action_size}] in [-1, 1], at 100 Hz")
    # the policy format it came from fixes the observation and action layouts a controller feeds
    helper.set_model_props(model, {"locust_mjx_policy_format": f"{FORMAT.name}/{policy.version}"})
    onnx.checker.check_model(model)
    return model


@dataclass
class ExportConfig:
    path: Annotated[Path, tyro.conf.Positional]
    """a run directory or an exported policy directory"""
    onnx: Path
    """where to write the ONNX model"""
    overwrite: bool = False
    """allow replacing an existing file"""


def run(cfg: ExportConfig) -> int:
    if cfg.onnx.exists() and not cfg.overwrite:
        print(f"export: {cfg.onnx} exists; pass --overwrite to replace it", file=sys.stderr)
        return 2
    try:
        import onnx
    except ImportError:
        print('export: needs the onnx package: pip install -e ".[export]"', file=sys.stderr)
        return 2
    try:
        model = to_onnx(Policy(cfg.path))
    except PolicyError as err:
        print(f"export: {err}", file=sys.stderr)
        return 2
    cfg.onnx.parent.mkdir(parents=True, exist_ok=True)
    onnx.save(model, cfg.onnx)
    print(f"wrote {cfg.onnx} ({cfg.onnx.stat().st_size} bytes): obs [batch, "
          f"{model.graph.input[0].type.tensor_type.shape.dim[1].dim_value}] -> action [batch, 9]")
    return 0


def main() -> None:
    sys.exit(run_command(ExportConfig, run))


if __name__ == "__main__":
    main()
