"""collect/ray/sweep: a sweep through python/cassette_ray on a local cluster of 1 and of 2 nodes
(each one CPU, loopback 127.0.0.2) against the single-process run (`collect --workers 1`).

Prints the time of each, the 2-node/1-node throughput ratio, the driver's fixed cost (connect, node
checks, plan, gather, completion: a 1-episode job on the 1-node cluster) and Ray's overhead per unit:
(1-node time - single-process time - fixed cost) / units. Run by `make bench`.
usage: python benches/ray_sweep.py [RECIPE] [SHARDS]
"""
import os
import shutil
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
    t = time.perf_counter()
    p = subprocess.run(argv, env=ENV, capture_output=True, text=True)
    if p.returncode != 0:
        sys.exit(f"failed: {' '.join(argv)}\n{p.stderr}")
    return time.perf_counter() - t


def main():
    recipe = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(ROOT, "collectors/speed-only.toml"))
    shards = sys.argv[2] if len(sys.argv) > 2 else "8"
    tmp = tempfile.mkdtemp()
    try:
        single = timed([BINARY, "-q", "collect", recipe, "--out", f"{tmp}/single", "--workers", "1"])
        results = {}
        for nodes in (1, 2):
            ray("stop", "--force")
            ray("start", "--head", "--node-ip-address", "127.0.0.2", "--port", ADDRESS.split(":")[1], "--num-cpus", "1",
                "--include-dashboard=false", "--disable-usage-stats", "--temp-dir", f"{tmp}/ray")
            if nodes == 2:
                ray("start", "--address", ADDRESS, "--node-ip-address", "127.0.0.2", "--num-cpus", "1", "--disable-usage-stats")
            if nodes == 1:
                fixed = timed([os.path.join(VENV, "python"), "-m", "cassette_ray", "collect", recipe, "--out", f"{tmp}/fixed",
                               "--address", ADDRESS, "--shards", "1", "--max-episodes", "1", "--binary", BINARY])
            results[nodes] = timed([os.path.join(VENV, "python"), "-m", "cassette_ray", "collect", recipe, "--out",
                                    f"{tmp}/ray{nodes}", "--address", ADDRESS, "--shards", shards, "--binary", BINARY])
        ray("stop", "--force")
        for name, t in [("single process", single), ("ray, 1 node", results[1]), ("ray, 2 nodes", results[2])]:
            print(f"collect/ray/sweep {name:<15} {t:7.2f} s")
        print(f"2-node / 1-node throughput: {results[1] / results[2]:.2f}x (ideal 2.00x)")
        print(f"driver fixed cost (1 episode, 1 unit): {fixed:.2f} s")
        per_unit = (results[1] - single - fixed) / int(shards)
        print(f"Ray overhead per unit: {per_unit * 1000:.0f} ms ({shards} units, 1 node vs one process, fixed cost taken off)")
    finally:
        subprocess.run([os.path.join(VENV, "ray"), "stop", "--force"], env=ENV, capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
