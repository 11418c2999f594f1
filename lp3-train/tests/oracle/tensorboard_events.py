"""TensorBoard's own reader of a log directory: request {"dir": PATH}; answer
{"files": N, "scalars": {tag: [[step, value], ...]}} as TensorBoard's EventAccumulator loads
them (every event kept: size_guidance 0)."""

import json
import os
import sys

from tensorboard.backend.event_processing import event_accumulator

request = json.load(sys.stdin)
files = [n for n in os.listdir(request["dir"]) if n.startswith("events.out.tfevents.")]
acc = event_accumulator.EventAccumulator(
    request["dir"], size_guidance={event_accumulator.SCALARS: 0}
)
acc.Reload()
scalars = {
    tag: [[e.step, e.value] for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]
}
json.dump({"files": len(files), "scalars": scalars}, sys.stdout)
