"""`python -m cassette_ray collect RECIPE --out DIR --address auto --shards 64` (or `study STUDY`, or `convert LOG... --recipe R`).

Reads the plan cassette prints (`collect --plan N`: unit, gather and complete lines; `convert
--plan N`: one unit per batch of logs and a complete line; `study --plan`: one `train` unit per run
left and a complete line), checks every node before any work starts (it sees the binary, the
assets and --out), runs each unit as one Ray task, then gathers the units' parts (collect) and runs
the completion step on the driver.

What reaches the workers: the task functions, pickled by value. The binary, the assets and --out
are paths every node must see (a shared filesystem). Ray retries a unit only when its worker dies (`max_retries`); a unit
that exits non-zero failed for a data reason and is reported with its command and stderr.
"""
import argparse
import ctypes
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import uuid


class UnitFailed(Exception):
    """A unit's cassette command exited non-zero: a data error, never retried."""


def _die_with_parent():
    # The cassette child must die with its Ray worker, so a retry never races an orphan.
    libc = ctypes.CDLL("libc.so.6", use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


def run_unit(argv, attempts_dir, unit_id):
    """Runs one unit's command; returns the node it ran on, raises UnitFailed on a non-zero exit.
    Each attempt leaves a file in attempts_dir (on the shared output folder), so the driver can
    say how often Ray ran a unit."""
    import ray
    node = ray.get_runtime_context().get_node_id()
    with open(os.path.join(attempts_dir, f"{unit_id.replace('/', '-')}.{uuid.uuid4().hex}"), "w") as f:
        f.write(node)
    p = subprocess.run(argv, capture_output=True, text=True, preexec_fn=_die_with_parent)
    if p.returncode not in (0, 3):  # 3: finished, diverged episodes left for the completion step
        raise UnitFailed(f"exit {p.returncode}: {' '.join(argv)}\n{p.stderr.strip()}")
    return node


def check_node(binary, assets, probe, shared):
    """What a node must see before it runs units; returns a list of problems (empty = fine)."""
    import socket
    host = socket.gethostname()
    problems = []
    if not os.access(binary, os.X_OK):
        problems.append(f"cassette binary {binary} is missing or not executable")
    if not os.path.isdir(assets):
        problems.append(f"asset directory {assets} is missing")
    try:
        with open(probe) as f:
            if f.read() != os.path.basename(probe):
                problems.append(f"output directory: {probe} holds other content")
    except OSError:
        problems.append(f"output directory {shared} is not shared: {probe} is not visible here")
    return [f"node {host}: {p}" for p in problems]


def _check_reachable(address):
    """ray.init waits minutes for a GCS that is not there; a refused connection is known at once."""
    import socket
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return  # "auto" or a name: ray.init finds out itself
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as e:
        raise SystemExit(f"error: no Ray cluster at --address {address}: {e}; start one with `ray start --head`")


_AUTH_HELP = """error: the Ray cluster at --address {address} wants an authentication token.
  Ray said: {error}
  Ray 2.61 and later start every cluster with token authentication on. Give the driver the
  cluster's token (`ray get-auth-token` on the head node prints it), one of:
    --auth-token-file PATH   a file holding the token (sets RAY_AUTH_TOKEN_PATH)
    RAY_AUTH_TOKEN=TOKEN     in the driver's environment
    ~/.ray/auth_token        Ray's default token file on this machine
  With Ray 2.52-2.60 also set RAY_AUTH_MODE=token, as on the nodes (--auth-token-file does)."""


def _is_auth_failure(e):
    """Ray names a missing or wrong token in its error text (UNAUTHENTICATED, or a message about
    the token or RAY_AUTH_MODE); there is no one exception class for it across versions."""
    text = f"{type(e).__name__}: {e}".lower()
    return any(w in text for w in ("unauthenticated", "auth token", "authentication", "ray_auth_mode", "auth_token"))


def parse_args(argv):
    ap = argparse.ArgumentParser(prog="python -m cassette_ray", description=__doc__.splitlines()[0])
    ap.add_argument("job", choices=["collect", "convert", "study"])
    ap.add_argument("inputs", nargs="+", help="collector recipe (collect), study file (study) or MCAP logs (convert)")
    ap.add_argument("--out", required=True, help="dataset or study folder on a filesystem every node sees")
    ap.add_argument("--recipe", help="convert: the converter recipe")
    ap.add_argument("--batches", type=int, default=8, help="convert: units to cut the logs into")
    ap.add_argument("--truth", help="convert: the simulated dataset the logs were recorded from")
    ap.add_argument("--skip-bad", action="store_true", help="convert: skip and count bad data")
    ap.add_argument("--force", action="store_true", help="convert: replace an existing dataset in --out")
    ap.add_argument("--address", default="auto", help="Ray cluster address (ray start --head prints it)")
    ap.add_argument("--auth-token-file", help="a file holding the cluster's token, for clusters with token "
                    "authentication (the default from Ray 2.61): sets RAY_AUTH_TOKEN_PATH and RAY_AUTH_MODE=token")
    ap.add_argument("--shards", type=int, default=64, help="collect: units to cut the recipe into")
    ap.add_argument("--resume", action="store_true", help="study: keep the finished runs of an earlier study in --out")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--max-episodes", type=int)
    ap.add_argument("--binary", default=shutil.which("cassette") or "target/release/cassette",
                    help="cassette binary, at a path every node sees")
    ap.add_argument("--assets", default=os.environ.get("CASSETTE_ASSETS"), help="asset directory every node sees")
    ap.add_argument("--num-cpus", type=float, default=1.0, help="CPUs per unit")
    ap.add_argument("--max-retries", type=int, default=3, help="retries of a unit whose worker died")
    a = ap.parse_args(argv)
    if a.job == "convert":
        if not a.recipe:
            ap.error("convert needs --recipe (a converter recipe, e.g. converters/cassie-ros2.toml)")
    elif len(a.inputs) != 1:
        ap.error(f"{a.job} takes one {'study file' if a.job == 'study' else 'recipe'}, got {len(a.inputs)}")
    else:
        a.recipe = a.inputs[0]
    return a


def plan(a):
    argv = [a.binary]
    if a.assets:
        argv += ["--assets", a.assets]
    if a.job == "study":
        argv += ["study", a.recipe, "--out", a.out, "--plan"] + (["--resume"] if a.resume else [])
    elif a.job == "convert":
        argv += ["convert", *a.inputs, "--recipe", a.recipe, "--out", a.out, "--plan", str(a.batches)]
        argv += (["--truth", a.truth] if a.truth else []) + (["--skip-bad"] if a.skip_bad else []) + (["--force"] if a.force else [])
    else:
        argv += ["collect", a.recipe, "--out", a.out, "--plan", str(a.shards)]
    if a.seed is not None:
        argv += ["--seed", str(a.seed)]
    if a.max_episodes is not None:
        argv += ["--max-episodes", str(a.max_episodes)]
    p = subprocess.run(argv, capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"error: cassette could not plan the job: {' '.join(argv)}\n{p.stderr.strip()}")
    lines = [json.loads(l) for l in p.stdout.splitlines() if l.strip()]
    for line in lines:
        if "argv" in line:
            line["argv"][0] = a.binary
    return lines


def say(msg):
    print(msg, file=sys.stderr, flush=True)


def main(argv=None):
    a = parse_args(sys.argv[1:] if argv is None else argv)
    a.binary = os.path.abspath(a.binary)
    a.out = os.path.abspath(a.out)
    a.recipe = os.path.abspath(a.recipe)
    if a.job == "convert":
        a.inputs = [os.path.abspath(p) for p in a.inputs]
        a.truth = a.truth and os.path.abspath(a.truth)
    if a.assets:
        a.assets = os.path.abspath(a.assets)
    if a.job == "collect" and os.path.exists(os.path.join(a.out, "manifest.json")):
        raise SystemExit(f"error: {a.out} already holds a complete dataset; pick another --out")

    _check_reachable(a.address)
    if a.auth_token_file:
        if not os.path.isfile(a.auth_token_file):
            raise SystemExit(f"error: --auth-token-file {a.auth_token_file} is not a file")
        os.environ["RAY_AUTH_TOKEN_PATH"] = os.path.abspath(a.auth_token_file)
        os.environ["RAY_AUTH_MODE"] = "token"
    import ray
    from ray import cloudpickle
    # The task functions travel pickled by value, so the workers need neither this package
    # installed nor a runtime environment built for it (which cost seconds per job).
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    t0 = time.time()
    try:
        ray.init(address=a.address, logging_level="ERROR", log_to_driver=False)
    except Exception as e:  # ConnectionError, or a RuntimeError naming the address
        if _is_auth_failure(e):
            raise SystemExit(_AUTH_HELP.format(address=a.address, error=e))
        raise SystemExit(f"error: no Ray cluster at --address {a.address}: {e}")
    say(f"cassette_ray: connected to {a.address} ({time.time() - t0:.1f} s)")
    try:
        return _run(ray, a)
    finally:
        ray.shutdown()


def _run(ray, a):
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
    lines = None
    assets = a.assets
    # A study's plan builds its datasets and creates --out (a study folder), and a convert's plan
    # names the folder its batches go to, so these come first.
    if not assets or a.job != "collect":
        lines = plan(a)
        units = [l for l in lines if l["kind"] == "unit"]
        assets = assets or (units[0]["inputs"][-1] if units else os.environ.get("CASSETTE_ASSETS", ""))
    if a.job == "collect":
        probe_dir, shared = os.path.join(a.out, ".units"), a.out
    elif a.job == "convert":
        probe_dir = next(l for l in lines if l["kind"] == "complete")["units"]
        shared = os.path.dirname(probe_dir)
    else:
        probe_dir, shared = a.out, a.out
    os.makedirs(probe_dir, exist_ok=True)
    token = f".probe-{uuid.uuid4().hex}"
    probe = os.path.join(probe_dir, token)
    with open(probe, "w") as f:
        f.write(token)
    nodes = [n for n in ray.nodes() if n["Alive"]]
    check = ray.remote(num_cpus=0)(check_node)
    refs = [check.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False))
            .remote(a.binary, assets, probe, shared) for n in nodes]
    t0 = time.time()
    problems = [p for ps in ray.get(refs, timeout=120) for p in ps]
    os.remove(probe)
    say(f"cassette_ray: checked {len(nodes)} nodes ({time.time() - t0:.1f} s)")
    if problems:
        say("error: not every node can run units:\n  " + "\n  ".join(problems))
        return 1
    lines = lines or plan(a)
    units = [l for l in lines if l["kind"] == "unit"]
    gather = next((l for l in lines if l["kind"] == "gather"), None)
    complete = next(l for l in lines if l["kind"] == "complete")
    say(f"cassette_ray: {len(units)} units on {len(nodes)} nodes")

    task = ray.remote(run_unit).options(num_cpus=a.num_cpus, max_retries=a.max_retries, retry_exceptions=False)
    attempts_dir = os.path.join(probe_dir, f".attempts-{uuid.uuid4().hex}")
    os.makedirs(attempts_dir)
    started = time.time()
    pending = {task.remote(u["argv"], attempts_dir, u["id"]): u for u in units}
    done, ran_on, retried = 0, set(), 0
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        u = pending.pop(ready[0])
        try:
            node = ray.get(ready[0])
        except Exception as e:
            for r in pending:
                ray.cancel(r, force=True)
            cause = getattr(e, "cause", None) or e
            say(f"error: unit {u['id']} failed: {cause}")
            shutil.rmtree(attempts_dir, ignore_errors=True)
            return 1
        done += 1
        ran_on.add(node)
        prefix = u["id"].replace("/", "-") + "."
        attempts = sum(1 for n in os.listdir(attempts_dir) if n.startswith(prefix))
        retried += attempts > 1
        say(f"cassette_ray: {done}/{len(units)} units done ({time.time() - started:.1f} s): "
            f"unit {u['id']} on node {node[:12]}, attempt {attempts}")
    shutil.rmtree(attempts_dir)
    say(f"cassette_ray: the units ran on {len(ran_on)} of {len(nodes)} nodes; {retried} needed a retry")

    if gather:
        os.makedirs(gather["into"], exist_ok=True)
        for src in gather["from"]:
            data = os.path.join(src, "data")
            for name in sorted(os.listdir(data)) if os.path.isdir(data) else []:
                if name.startswith("part-") and name.endswith(".parquet"):
                    os.replace(os.path.join(data, name), os.path.join(gather["into"], name))
    t0 = time.time()
    p = subprocess.run(complete["argv"], capture_output=True, text=True)
    say(f"cassette_ray: completion step ran ({time.time() - t0:.1f} s)")
    if p.returncode != 0:
        say(f"error: the completion step failed: {' '.join(complete['argv'])}\n{p.stderr.strip()}")
        return 1
    for line in p.stdout.splitlines():  # "collected 0 episodes": every episode came from a unit
        say(f"cassette_ray: completion: {line}")
    if a.job == "collect":
        shutil.rmtree(os.path.join(a.out, ".units"))
    elif a.job == "convert":
        shutil.rmtree(complete["units"])
    say(f"cassette_ray: {a.job} complete in {a.out} ({time.time() - started:.1f} s)")
    return 0
