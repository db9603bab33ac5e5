"""Oracle for the apex control loop: runs ../shared/reference/apex_loop.py's loop (its loader, its
observation, its PD loop) for a few policy steps and prints what it saw, as JSON, so the Rust port
can be compared value by value.
usage: apex_oracle.py REFERENCE_DIR ASSETS_DIR POLICY_STEPS SPEED PHASE_ADD"""
import json, math, sys
import numpy as np

sys.path.insert(0, sys.argv[1])
import apex_loop as ref  # noqa: E402
import mujoco as mj  # noqa: E402

assets, steps, speed, phase_add = sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
W = ref.load_apex(f"{assets}/policies/apex/nodelta_neutral_StateEst_symmetry_speed0-3_freq1-2.actor.pt")
m = mj.MjModel.from_xml_path(f"{assets}/agility_cassie/scene.xml")
d = mj.MjData(m)
gear, lim = m.actuator_gear[:, 0], m.actuator_ctrlrange[:, 1]


def pol(x):
    x = (x - W["obs_mean"]) / W["obs_std"]
    for l in range(2):
        x = np.maximum(0, W[f"actor_layers.{l}.weight"] @ x + W[f"actor_layers.{l}.bias"])
    return W["means.weight"] @ x + W["means.bias"]


mj.mj_resetData(m, d)
d.qpos[:] = ref.RESET
mj.mj_forward(m, d)
phase, prev_v = 0.0, d.qvel[0:3].copy()
out = {"obs": [], "action": [], "qpos": []}
for _ in range(steps):
    q = d.qpos[3:7].copy()
    q = -q if q[0] < 0 else q
    acc = (d.qvel[0:3] - prev_v) / 0.03
    prev_v = d.qvel[0:3].copy()
    clock = [math.sin(2 * math.pi * phase / 27), math.cos(2 * math.pi * phase / 27)]
    obs = np.concatenate([[d.qpos[2]], q, d.qpos[ref.MP], d.qvel[0:3], d.qvel[3:6], d.qvel[ref.MV], acc,
                          d.qpos[ref.JP6], d.qvel[ref.JV6], clock, [speed]])
    action = pol(obs)
    target = action + ref.OFF
    out["obs"].append(obs.tolist())
    out["action"].append(action.tolist())
    out["qpos"].append(d.qpos.tolist())
    for _ in range(60):
        d.ctrl[:] = np.clip((ref.P * (target - d.qpos[ref.MP]) - ref.D * d.qvel[ref.MV]) / gear, -lim, lim)
        mj.mj_step(m, d)
    phase = phase + phase_add if phase + phase_add <= 27 else 0.0
print(json.dumps(out))
