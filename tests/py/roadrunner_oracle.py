"""Oracle for the roadrunner control loop, written independently of the Rust port from the public
roadrunner description: 50 Hz policy (40 steps of 2 kHz), torque = kp·(target − q) with kd as the
motor dofs' model damping, motor torque capped by clip(2·ctrlmax − twmax·|actuator velocity|, 0,
ctrlmax) with twmax = 2·ctrlmax / (rpm·2π/60), a torque ring buffer of 7 slots (6-step delay), the
heading offset advanced before stepping, and the 0.7 s clock (LocomotionClockEnv inputs).
Prints observations, actions and qpos per policy step as JSON.
usage: roadrunner_oracle.py ASSETS_DIR POLICY_FILE POLICY_STEPS SPEED TURN_RATE CLOCK(0|1)"""
import json, math, os, sys
import numpy as np
import mujoco as mj

sys.path.insert(0, os.path.dirname(__file__))
import policy_ref  # noqa: E402

assets, policy_file = sys.argv[1], sys.argv[2]
steps, speed, turn, clock = int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5]), sys.argv[6] == "1"
top, sd = policy_ref.load_roadrunner(policy_file)

MP = [7, 8, 9, 14, 20, 21, 22, 23, 28, 34]
MV = [6, 7, 8, 12, 18, 19, 20, 21, 25, 31]
JP, JV = [15, 16, 29, 30], [13, 14, 26, 27]
OFF = np.array([0.0045, 0, 0.4973, -1.1997, -1.5968] * 2)
KP = np.array([80, 80, 110, 110, 50] * 2, float)
KD = np.array([8, 8, 10, 10, 5] * 2, float)
RESET = [0, 0, 1.01, 1, 0, 0, 0, 0.0045, 0, 0.4973, 0.9785, -0.0164, 0.01787, -0.2049, -1.1997, 0, 1.4267,
         0, -1.5244, 1.5244, -1.5968, -0.0045, 0, 0.4973, 0.9786, 0.00386, -0.01524, -0.2051, -1.1997, 0, 1.4267,
         0, -1.5244, 1.5244, -1.5968]

m = mj.MjModel.from_xml_path(f"{assets}/agility_cassie/scene.xml")
d = mj.MjData(m)
m.dof_damping[MV] = KD
ctrlmax, gear = m.actuator_ctrlrange[:, 1], m.actuator_gear[:, 0]
twmax = 2 * ctrlmax / (m.actuator_user[:, 0] * 2 * math.pi / 60)
buf, slot = np.zeros((7, 10)), 0

# Step-by-step LSTM (same maths as policy_ref.lstm_run, keeping state between calls).
layers = sum(1 for k in sd if k.startswith("lstm.weight_ih_l"))
H = sd["lstm.weight_hh_l0"].shape[1]
h, c = [np.zeros(H) for _ in range(layers)], [np.zeros(H) for _ in range(layers)]
mean = np.asarray(top["welford_state_mean"], float)
std = np.sqrt(np.asarray(top["welford_state_mean_diff"], float) / top["welford_state_n"])
sig = lambda v: 1 / (1 + np.exp(-v))  # noqa: E731


def act(x):
    inp = (np.asarray(x, np.float32).astype(np.float64) - mean) / std
    for k in range(layers):
        g = sd[f"lstm.weight_ih_l{k}"] @ inp + sd[f"lstm.bias_ih_l{k}"] + sd[f"lstm.weight_hh_l{k}"] @ h[k] + sd[f"lstm.bias_hh_l{k}"]
        i, f, gg, o = sig(g[:H]), sig(g[H:2 * H]), np.tanh(g[2 * H:3 * H]), sig(g[3 * H:])
        c[k] = f * c[k] + i * gg
        h[k] = o * np.tanh(c[k])
        inp = h[k]
    return sd["means.weight"] @ inp + sd["means.bias"]


def heading_quat(q, heading):
    # q_yaw(-heading) ⊗ q, w kept non-negative.
    a = [math.cos(-heading / 2), 0, 0, math.sin(-heading / 2)]
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = q
    r = np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                  w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])
    return -r if r[0] < 0 else r


mj.mj_resetData(m, d)
d.qpos[:] = RESET
mj.mj_forward(m, d)
heading, phase = 0.0, 0.0
out = {"obs": [], "action": [], "qpos": []}
for _ in range(steps):
    obs = np.concatenate([heading_quat(d.qpos[3:7], heading), d.qvel[3:6], d.qpos[MP], d.qvel[MV], d.qpos[JP], d.qvel[JV],
                          [speed, 0, turn]])
    if clock:
        a = 2 * math.pi * phase / 0.7
        obs = np.concatenate([obs, [0.5, 0.5, 0, 0.5, math.sin(a), math.cos(a)]])
    action = act(obs)
    out["obs"].append(obs.tolist())
    out["action"].append(action.tolist())
    out["qpos"].append(d.qpos.tolist())
    target = np.asarray(action, np.float32).astype(np.float64) + OFF
    heading += turn / 50
    for _ in range(40):
        d.ctrl[:] = buf[slot]
        tlim = np.clip(2 * ctrlmax - twmax * np.abs(d.actuator_velocity), 0, ctrlmax)
        buf[slot] = np.minimum(tlim, KP * (target - d.qpos[MP]) / gear)
        slot = (slot + 1) % 7
        mj.mj_step(m, d)
    phase += 0.02
    if phase > 0.7:
        phase -= 0.7
print(json.dumps(out))
