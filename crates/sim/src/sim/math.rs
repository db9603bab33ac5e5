//! Small quaternion and frame helpers (w-first quaternions, as MuJoCo stores them).

pub fn quat_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [w1, x1, y1, z1] = a;
    let [w2, x2, y2, z2] = b;
    [
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ]
}

/// Rotation about z by `yaw` radians.
pub fn quat_yaw(yaw: f64) -> [f64; 4] {
    let h = 0.5 * yaw;
    [h.cos(), 0.0, 0.0, h.sin()]
}

/// Rotates a world vector into a frame yawed by `yaw` (i.e. applies R_z(-yaw)).
pub fn rotate_into_yaw(v: [f64; 3], yaw: f64) -> [f64; 3] {
    let (s, c) = yaw.sin_cos();
    [c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]]
}

/// Yaw angle of a quaternion (rotation about world z).
pub fn yaw_of(q: [f64; 4]) -> f64 {
    let [w, x, y, z] = q;
    (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
}

/// Roll and pitch of a quaternion (ZYX convention).
pub fn roll_pitch_of(q: [f64; 4]) -> (f64, f64) {
    let [w, x, y, z] = q;
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    (roll, pitch)
}

/// Rotates a body-frame vector into the world by quaternion `q`.
pub fn rotate_by(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let p = quat_mul(quat_mul(q, [0.0, v[0], v[1], v[2]]), [q[0], -q[1], -q[2], -q[3]]);
    [p[1], p[2], p[3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_round_trip() {
        for &yaw in &[0.0, 0.3, -1.2, 2.9] {
            assert!((yaw_of(quat_yaw(yaw)) - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn rotate_into_yaw_undoes_yaw() {
        let v = [1.0, 0.5, -0.2];
        let w = rotate_by(quat_yaw(0.7), v);
        let back = rotate_into_yaw(w, 0.7);
        for i in 0..3 {
            assert!((back[i] - v[i]).abs() < 1e-12);
        }
    }
}
