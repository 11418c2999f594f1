"""Runs an ONNX policy with onnxruntime on the inputs lp3's test gives it.

Reads one JSON object from stdin: {"model": PATH, "obs": [[...]], "preference": [[...]]}.
Checks the model with onnx's full checker (schema, types, shape inference) first, then writes
{"mean": [[...]], "std": [[...]], "action": [[...]], "inputs": [...], "outputs": [...],
"opset": N, "metadata": {...}} to stdout.
"""

import json
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import numpy_helper
from onnx.reference import ReferenceEvaluator


def float64_outputs(model: onnx.ModelProto, feeds: dict) -> list:
    """The same graph evaluated by onnx's numpy reference evaluator in float64: every float
    constant, input and output widened, so the rounding of either float32 implementation shows
    against it."""
    wide = onnx.ModelProto()
    wide.CopyFrom(model)
    for i, t in enumerate(wide.graph.initializer):
        if t.data_type == onnx.TensorProto.FLOAT:
            t.CopyFrom(numpy_helper.from_array(numpy_helper.to_array(t).astype(np.float64), t.name))
    for v in list(wide.graph.input) + list(wide.graph.output):
        v.type.tensor_type.elem_type = onnx.TensorProto.DOUBLE
    evaluator = ReferenceEvaluator(wide)
    return evaluator.run(["mean", "std", "action"], {k: v.astype(np.float64) for k, v in feeds.items()})


def main() -> None:
    request = json.load(sys.stdin)
    model = onnx.load(request["model"])
    onnx.checker.check_model(model, full_check=True)
    options = ort.SessionOptions()
    options.log_severity_level = 3
    session = ort.InferenceSession(request["model"], options, providers=["CPUExecutionProvider"])
    feeds = {
        "obs": np.asarray(request["obs"], dtype=np.float32),
        "preference": np.asarray(request["preference"], dtype=np.float32),
    }
    mean, std, action = session.run(["mean", "std", "action"], feeds)
    mean64, std64, action64 = float64_outputs(model, feeds)
    json.dump(
        {
            "mean": mean.tolist(),
            "std": std.tolist(),
            "action": action.tolist(),
            "float64": {"mean": mean64.tolist(), "std": std64.tolist(), "action": action64.tolist()},
            "inputs": [i.name for i in session.get_inputs()],
            "outputs": [o.name for o in session.get_outputs()],
            "opset": model.opset_import[0].version,
            "metadata": {p.key: json.loads(p.value) for p in model.metadata_props},
        },
        sys.stdout,
    )


if __name__ == "__main__":
    main()
