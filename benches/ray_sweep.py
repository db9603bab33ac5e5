"""collect/ray/sweep: a sweep through python/cassette_ray on a local cluster of 1 and of 2 nodes
(each one CPU, loopback 127.0.0.2) against the single-process run (`collect --workers 1`), and
the machine's own two-core scaling (`collect --workers 2` against `--workers 1`), the most two
nodes on this machine can give.

The three are interleaved round by round (the machine is shared and noisy) and the medians are
printed: the time of each, the 2-node/1-node throughput ratio (target: within 15% of 2x), the same
ratio for the unit phase alone (the driver's own time taken off), the driver's fixed cost (connect,
node checks, plan, gather, completion: a 1-episode job on 1 node) and Ray's overhead per unit:
(1-node time - single-process time - fixed cost) / units. Run by `make bench`.
usage: python benches/ray_sweep.py [RECIPE] [SHARDS] [ROUNDS]  (default: the paper-scale sweep,
155 episodes in 24 shards, 3 rounds; about 20 minutes on 2 cores)
"""
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VENV = os.path.join(ROOT, ".deps/venv/bin")
BINARY = os.path.join(ROOT, "target/release/cassette")
ADDRESS = "127.0.0.2:26383"
ENV = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", PYTHONPATH=os.path.join(ROOT, "python"))


def ray(*args):
    subprocess.run([os.path.join(VENV, "ray"), *args], env=ENV, check=True, capture_output=True)


def timed(argv):
    """Wall time of a command, and the driver's unit phase when it printed one."""
    t = time.perf_counter()
    p = subprocess.run(argv, env=ENV, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(argv)}\n{p.stderr}")
    phases = re.findall(r"units done \(([0-9.]+) s\)", p.stderr)
    return time.perf_counter() - t, float(phases[-1]) if phases else None


def cluster(nodes, tmp):
    ray("stop", "--force")
    ray("start", "--head", "--node-ip-address", "127.0.0.2", "--port", ADDRESS.split(":")[1], "--num-cpus", "1",
        "--include-dashboard=false", "--disable-usage-stats", "--temp-dir", f"{tmp}/ray")
    if nodes == 2:
        ray("start", "--address", ADDRESS, "--node-ip-address", "127.0.0.2", "--num-cpus", "1", "--disable-usage-stats")


def driver(recipe, out, shards, *extra):
    return [os.path.join(VENV, "python"), "-m", "cassette_ray", "collect", recipe, "--out", out,
            "--address", ADDRESS, "--shards", str(shards), "--binary", BINARY, *extra]


def main():
    recipe = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "collectors/paper-scale.toml"))
    shards = int(sys.argv[2]) if len(sys.argv) > 2 else 24
    rounds = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    tmp = tempfile.mkdtemp()
    runs = {"single": [], "single2": [], 1: [], 2: [], "fixed": []}
    phase = {1: [], 2: []}
    try:
        for r in range(rounds):
            runs["single"].append(timed([BINARY, "-q", "collect", recipe, "--out", f"{tmp}/single{r}", "--workers", "1"])[0])
            runs["single2"].append(timed([BINARY, "-q", "collect", recipe, "--out", f"{tmp}/single2-{r}", "--workers", "2"])[0])
            for nodes in (1, 2):
                cluster(nodes, tmp)
                if nodes == 1:
                    runs["fixed"].append(timed(driver(recipe, f"{tmp}/fixed{r}", 1, "--max-episodes", "1"))[0])
                t, p = timed(driver(recipe, f"{tmp}/ray{nodes}-{r}", shards))
                runs[nodes].append(t)
                phase[nodes].append(p)
            print(f"round {r + 1}: single {runs['single'][-1]:.2f} s, 2 workers {runs['single2'][-1]:.2f} s, 1 node {runs[1][-1]:.2f} s, 2 nodes {runs[2][-1]:.2f} s",
                  file=sys.stderr, flush=True)
        ray("stop", "--force")
        med = {k: statistics.median(v) for k, v in runs.items()}
        for name, k in [("single process", "single"), ("one, 2 workers", "single2"), ("ray, 1 node", 1), ("ray, 2 nodes", 2)]:
            print(f"collect/ray/sweep {name:<15} {med[k]:7.2f} s  (median of {rounds})")
        ratio = statistics.median(a / b for a, b in zip(runs[1], runs[2]))
        verdict = "within" if ratio >= 2 * 0.85 else "outside"
        print(f"2-node / 1-node throughput: {ratio:.2f}x (ideal 2.00x; {verdict} 15% of it)")
        unit_ratio = statistics.median(a / b for a, b in zip(phase[1], phase[2]))
        print(f"  unit phase alone (driver's own time taken off): {unit_ratio:.2f}x")
        machine = statistics.median(a / b for a, b in zip(runs["single"], runs["single2"]))
        print(f"this machine's own 2-core scaling (one process, --workers 2 vs 1): {machine:.2f}x;"
              f" Ray's 2-node scaling is {ratio / machine:.0%} of it ({unit_ratio / machine:.0%} for the unit phase)")
        print(f"driver fixed cost (1 episode, 1 unit): {med['fixed']:.2f} s")
        per_unit = (med[1] - med["single"] - med["fixed"]) / shards
        print(f"Ray overhead per unit: {per_unit * 1000:.0f} ms ({shards} units, 1 node vs one process, fixed cost taken off)")
    finally:
        subprocess.run([os.path.join(VENV, "ray"), "stop", "--force"], env=ENV, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
