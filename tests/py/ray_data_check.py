"""Ray Data over a collected dataset on the cluster at argv[1]: read_parquet(DIR/data), the per-command
mean reward pipeline of docs/ray.md, and totals that must equal `cassette inspect --json` (argv[3])."""
import json
import sys

import ray

address, d, inspect_json = sys.argv[1], sys.argv[2], sys.argv[3]
want = json.load(open(inspect_json))["summary"]
ray.init(address=address, logging_level="ERROR", log_to_driver=False)
ds = ray.data.read_parquet(f"{d}/data", columns=["command_speed", "command_turn_rate", "rewards"])
per_command = ds.groupby(["command_speed", "command_turn_rate"]).aggregate(
    ray.data.aggregate.Count(), ray.data.aggregate.Sum("rewards"), ray.data.aggregate.Mean("rewards")).take_all()
n = sum(r["count()"] for r in per_command)
mean = sum(r["sum(rewards)"] for r in per_command) / n
assert n == want["transitions"], (n, want["transitions"])
assert abs(mean - want["mean_reward"]) < 1e-6 * max(1.0, abs(want["mean_reward"])), (mean, want["mean_reward"])
assert len(per_command) == want["episodes"], per_command  # one episode per command in the test recipe
print(json.dumps({"transitions": n, "mean_reward": mean, "commands": len(per_command)}))
