//! Leg kinematics through the MuJoCo model: rebuild a full configuration from what a robot log
//! measures (pelvis pose, 10 motor encoders, shin and tarsus encoders), close the achilles-rod
//! loop to find the unmeasured heel-spring angles, and give foot positions, velocities and
//! Jacobians. Uses MuJoCo's safe kinematics calls only (`mj_kinematics`, `mj_comPos`, `mj_jac`);
//! nothing here steps the physics.
//!
//! Heel spring (no encoder on Cassie): the achilles rod is a rigid link of length L from its ball
//! joint on the hip-pitch body to an anchor on the heel-spring body. With every other joint set,
//! the anchor's distance from the ball centre is a function d(q_heel) of the heel-spring angle
//! only, and q_heel solves d(q_heel) = L (1-D Newton with a numeric slope, from 0). The
//! simulator closes the loop with a soft constraint, so its own heel angle differs slightly.
use std::path::Path;
use std::sync::Arc;

use mujoco_rs::prelude::*;
use nalgebra::{Matrix3, Rotation3, SMatrix, Unit, Vector3};

use crate::sim::cassie::{MOTOR_QPOS, MOTOR_QVEL, NQ, NV, SPRING_QPOS, SPRING_QVEL, STANDING_QPOS};
use cassette_data::error::{Error, Result};

/// qpos / qvel indices of the heel springs (left, right): not measured, solved from the loop.
pub const HEEL_QPOS: [usize; 2] = [17, 31];
pub const HEEL_QVEL: [usize; 2] = [15, 28];

/// A foot's translational Jacobian (world frame, 3 × nv) at its body origin.
pub type FootJacobian = SMatrix<f64, 3, NV>;

/// The achilles-rod loop of one leg, from the model.
#[derive(Debug, Clone)]
struct HeelLoop {
    rod_body: usize,
    heel_body: usize,
    /// Heel-spring hinge: anchor and axis in the heel-spring body frame.
    joint_pos: Vector3<f64>,
    joint_axis: Unit<Vector3<f64>>,
    /// The rod's attachment point in the heel-spring body frame, and the rod length.
    anchor: Vector3<f64>,
    length: f64,
}

pub struct Kinematics {
    /// Shared by every duplicate: a model copy costs more than converting a short log.
    model: Arc<MjModel>,
    /// The configuration with both heel springs at zero: a heel spring is a leaf body (checked
    /// at load), so its angle moves nothing else, and its rod anchor is rotated by hand.
    data: MjData<Arc<MjModel>>,
    /// The heel-spring angles of the configuration `data` holds (rad).
    heel: [f64; 2],
    foot_bodies: [usize; 2],
    loops: [HeelLoop; 2],
    /// Joint stiffness (N·m/rad) of the shin and heel springs, from the model.
    pub k_shin: f64,
    pub k_heel: f64,
    /// Where the IMU sits in the pelvis frame (m): the `imu` site, on the pelvis body.
    pub imu_offset: [f64; 3],
    /// Each foot's collision capsule, where it touches the ground.
    pub soles: [Sole; 2],
}

/// A foot's collision capsule in the foot frame: the centres of its two end spheres (m), heel
/// then toe, and their radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sole {
    pub ends: [Vector3<f64>; 2],
    pub radius: f64,
}

/// Measured inputs for one instant (the log's encoders and a pelvis estimate).
#[derive(Debug, Clone, Copy, Default)]
pub struct Encoders {
    /// Motor positions and velocities in `MOTOR_NAMES` order (rad, rad/s).
    pub motor_pos: [f64; 10],
    pub motor_vel: [f64; 10],
    /// Left shin, left tarsus, right shin, right tarsus (rad, rad/s).
    pub spring_pos: [f64; 4],
    pub spring_vel: [f64; 4],
}

impl Encoders {
    /// From `/joint_states` positions and velocities in the hardware-log order (the 10 motors,
    /// then left shin, left tarsus, right shin, right tarsus).
    pub fn from_joint_states(pos: &[f64], vel: &[f64]) -> Encoders {
        Encoders {
            motor_pos: std::array::from_fn(|i| pos[i]),
            motor_vel: std::array::from_fn(|i| vel[i]),
            spring_pos: std::array::from_fn(|i| pos[10 + i]),
            spring_vel: std::array::from_fn(|i| vel[10 + i]),
        }
    }
}

impl Kinematics {
    /// Loads `scene.xml` from an agility_cassie folder.
    pub fn load(model_dir: &Path) -> Result<Kinematics> {
        let scene = model_dir.join("scene.xml");
        Kinematics::from_model(crate::sim::compiled::load(&scene)?, &scene)
    }

    /// The kinematics of a compiled Cassie model (`scene` names it in errors).
    pub fn from_model(model: MjModel, scene: &Path) -> Result<Kinematics> {
        let scene = scene.to_path_buf();
        let id = |kind, name: &str| {
            model
                .name_to_id(kind, name)
                .ok_or_else(|| Error::invalid(&scene, "model", format!("no object named {name}")))
        };
        let foot_bodies = [id(MjtObjBase::mjOBJ_BODY, "left-foot")?, id(MjtObjBase::mjOBJ_BODY, "right-foot")?];
        let shin = id(MjtObjBase::mjOBJ_JOINT, "left-shin")?;
        let (k_shin, k_heel) =
            (model.jnt_stiffness()[shin], model.jnt_stiffness()[id(MjtObjBase::mjOBJ_JOINT, "left-heel-spring")?]);
        let mut loops = Vec::new();
        for side in ["left", "right"] {
            let rod_body = id(MjtObjBase::mjOBJ_BODY, &format!("{side}-achilles-rod"))?;
            let heel_body = id(MjtObjBase::mjOBJ_BODY, &format!("{side}-heel-spring"))?;
            let joint = id(MjtObjBase::mjOBJ_JOINT, &format!("{side}-heel-spring"))?;
            let eq = (0..model.ffi().neq as usize)
                .find(|&e| model.eq_obj1id()[e] as usize == rod_body && model.eq_obj2id()[e] as usize == heel_body)
                .ok_or_else(|| {
                    Error::invalid(
                        &scene,
                        "equality",
                        format!("no connect constraint between {side}-achilles-rod and {side}-heel-spring"),
                    )
                })?;
            let d = model.eq_data()[eq];
            let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
            loops.push(HeelLoop {
                rod_body,
                heel_body,
                joint_pos: v(model.jnt_pos()[joint]),
                joint_axis: Unit::new_normalize(v(model.jnt_axis()[joint])),
                anchor: Vector3::new(d[3], d[4], d[5]),
                length: Vector3::new(d[0], d[1], d[2]).norm(),
            });
        }
        let loops: [HeelLoop; 2] = loops.try_into().expect("two legs");
        if let Some(l) = loops.iter().find(|l| model.body_parentid().iter().any(|&p| p as usize == l.heel_body)) {
            let why = "has child bodies (the kinematics take a heel spring to move nothing else)";
            return Err(Error::invalid(&scene, format!("body {}", l.heel_body), why));
        }
        let imu = id(MjtObjBase::mjOBJ_SITE, "imu")?;
        if model.site_bodyid()[imu] as usize != id(MjtObjBase::mjOBJ_BODY, "cassie-pelvis")? {
            return Err(Error::invalid(&scene, "site imu", "is not on the pelvis body"));
        }
        let imu_offset = model.site_pos()[imu];
        let sole = |side: usize| {
            let body = foot_bodies[side];
            let g = (0..model.ffi().ngeom as usize)
                .find(|&g| {
                    model.geom_bodyid()[g] as usize == body && model.geom_type()[g] == MjtGeomBase::mjGEOM_CAPSULE
                })
                .ok_or_else(|| Error::invalid(&scene, "foot", "a foot body has no collision capsule"))?;
            let [w, x, y, z] = model.geom_quat()[g];
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let (centre, size) = (Vector3::from(model.geom_pos()[g]), model.geom_size()[g]);
            let half = q * Vector3::new(0.0, 0.0, size[1]);
            Ok::<Sole, Error>(Sole { ends: [centre - half, centre + half], radius: size[0] })
        };
        let soles = [sole(0)?, sole(1)?];
        let model = Arc::new(model);
        let data = MjData::new(model.clone());
        let mut k = Kinematics { model, data, heel: [0.0; 2], foot_bodies, loops, k_shin, k_heel, imu_offset, soles };
        k.update(&STANDING_QPOS);
        // Heel first: the end behind in the standing pose (the pelvis faces +x).
        for side in 0..2 {
            let [a, b] = k.soles[side].ends;
            if k.foot_point(side, &a).x > k.foot_point(side, &b).x {
                k.soles[side].ends = [b, a];
            }
        }
        Ok(k)
    }

    /// Another kinematics of the same model (its own data, the model shared).
    pub fn duplicate(&self) -> Kinematics {
        let mut k = Kinematics {
            model: self.model.clone(),
            data: MjData::new(self.model.clone()),
            loops: self.loops.clone(),
            ..*self
        };
        k.update(&STANDING_QPOS);
        k
    }

    /// A full configuration from a pelvis pose (world position, w-first quaternion) and the
    /// encoders. Unmeasured joints keep the standing pose except the heel springs, which are
    /// solved from the loop. Leaves the kinematics computed for that configuration.
    pub fn configure(&mut self, pelvis_pos: [f64; 3], pelvis_quat: [f64; 4], enc: &Encoders) -> [f64; NQ] {
        let mut q = STANDING_QPOS;
        q[..3].copy_from_slice(&pelvis_pos);
        q[3..7].copy_from_slice(&pelvis_quat);
        for i in 0..10 {
            q[MOTOR_QPOS[i]] = enc.motor_pos[i];
        }
        for i in 0..4 {
            q[SPRING_QPOS[i]] = enc.spring_pos[i];
        }
        self.solve_heels(&mut q);
        self.data.com_pos();
        q
    }

    /// A velocity vector for `configure`'s configuration: pelvis linear velocity (world frame)
    /// and angular velocity (body frame, as MuJoCo's free joint), encoders; other dofs zero.
    pub fn velocity(lin_world: [f64; 3], ang_body: [f64; 3], enc: &Encoders) -> [f64; NV] {
        let mut v = [0.0; NV];
        v[..3].copy_from_slice(&lin_world);
        v[3..6].copy_from_slice(&ang_body);
        for i in 0..10 {
            v[MOTOR_QVEL[i]] = enc.motor_vel[i];
        }
        for i in 0..4 {
            v[SPRING_QVEL[i]] = enc.spring_vel[i];
        }
        v
    }

    /// Runs forward kinematics (and the com-based quantities `mj_jac` needs) at `q`.
    pub fn update(&mut self, q: &[f64; NQ]) {
        let mut q = *q;
        for side in 0..2 {
            self.heel[side] = std::mem::take(&mut q[HEEL_QPOS[side]]);
        }
        self.data.qpos_mut().copy_from_slice(&q);
        self.data.kinematics();
        self.data.com_pos();
    }

    /// Sets both heel-spring angles in `q` so both achilles rods have their length.
    pub fn solve_heels(&mut self, q: &mut [f64; NQ]) {
        // The heel angle moves neither the rod's ball nor the heel-spring body frame at zero, so
        // one kinematics pass with the heels at zero serves every Newton step, and (the heel
        // spring a leaf) every reading after it.
        HEEL_QPOS.iter().for_each(|&i| q[i] = 0.0);
        self.data.qpos_mut().copy_from_slice(q);
        self.data.kinematics();
        for side in 0..2 {
            self.heel[side] = self.solve_heel(side);
            q[HEEL_QPOS[side]] = self.heel[side];
        }
    }

    /// Where the rod's anchor on a heel spring is at heel angle `h`, in the world (the data's
    /// heel springs are at zero: turn the anchor about the hinge by hand).
    fn heel_anchor(&self, side: usize, h: f64) -> Vector3<f64> {
        let l = &self.loops[side];
        let (xpos, xmat) = (self.data.xpos(), self.data.xmat());
        // xmat is row-major.
        let r = Matrix3::from_row_slice(&xmat[l.heel_body]);
        Vector3::from(xpos[l.heel_body])
            + r * (l.joint_pos + Rotation3::from_axis_angle(&l.joint_axis, h) * (l.anchor - l.joint_pos))
    }

    fn solve_heel(&self, side: usize) -> f64 {
        let l = &self.loops[side];
        let ball = Vector3::from(self.data.xpos()[l.rod_body]);
        // xmat is row-major.
        let r = Matrix3::from_row_slice(&self.data.xmat()[l.heel_body]);
        // Newton on f(h) = |A(h) − B| − L: f' = n · R (a × Rot(h) (anchor − hinge)), n the rod's
        // direction and a the hinge axis.
        let mut qh = 0.0;
        for _ in 0..8 {
            let a = self.heel_anchor(side, qh);
            let turned = Rotation3::from_axis_angle(&l.joint_axis, qh) * (l.anchor - l.joint_pos);
            let rod = a - ball;
            let length = rod.norm();
            let slope = (rod / length).dot(&(r * l.joint_axis.cross(&turned)));
            if slope.abs() < 1e-9 {
                break;
            }
            let step = ((length - l.length) / slope).clamp(-0.2, 0.2);
            qh -= step;
            if step.abs() < 1e-10 {
                break;
            }
        }
        qh
    }

    /// ∂h/∂q of one leg's heel-spring angle h against its shin and tarsus angles, with the loop
    /// closed (after `update` / `configure` at a solved configuration). The rod keeps its length,
    /// f = |A − B| − L = 0 (A the rod's anchor on the heel spring, B the rod's ball), so by the
    /// implicit-function theorem ∂h/∂q = −(∂f/∂q) / (∂f/∂h), with ∂f/∂q = n·(J_A − J_B) and n the
    /// rod's direction: two Jacobians instead of two more loop solves.
    pub fn heel_derivatives(&self, side: usize, shin_dof: usize, tarsus_dof: usize) -> [f64; 2] {
        let l = &self.loops[side];
        // The hinge's axis and anchor, and so J_A's columns, are the same at every heel angle.
        let a = self.heel_anchor(side, self.heel[side]);
        let b = Vector3::from(self.data.xpos()[l.rod_body]);
        let n = (a - b).normalize();
        let (ja, jb) = (self.point_jacobian(&a.into(), l.heel_body), self.point_jacobian(&b.into(), l.rod_body));
        let df = |dof: usize| n.dot(&(ja.column(dof) - jb.column(dof)));
        let dh = df(HEEL_QVEL[side]);
        [-df(shin_dof) / dh, -df(tarsus_dof) / dh]
    }

    /// World position of a foot body origin (after `update` / `configure`).
    pub fn foot_position(&self, side: usize) -> [f64; 3] {
        self.data.xpos()[self.foot_bodies[side]]
    }

    /// World position of a point given in a foot's frame (after `update` / `configure`).
    pub fn foot_point(&self, side: usize, local: &Vector3<f64>) -> Vector3<f64> {
        let body = self.foot_bodies[side];
        let r = Matrix3::from_row_slice(&self.data.xmat()[body]);
        Vector3::from(self.data.xpos()[body]) + r * local
    }

    /// Translational Jacobian of a point given in a foot's frame.
    pub fn foot_point_jacobian(&self, side: usize, local: &Vector3<f64>) -> FootJacobian {
        self.point_jacobian(&self.foot_point(side, local).into(), self.foot_bodies[side])
    }

    /// Translational Jacobian of a foot body origin (after `update` / `configure`).
    pub fn foot_jacobian(&self, side: usize) -> FootJacobian {
        let body = self.foot_bodies[side];
        self.point_jacobian(&self.data.xpos()[body], body)
    }

    /// World velocity of a foot's centre of mass, J(q) · q̇ (the point MuJoCo's
    /// `mj_objectVelocity` reports for a body, so estimate and truth describe the same point).
    pub fn foot_velocity(&self, side: usize, qvel: &[f64; NV]) -> [f64; 3] {
        let body = self.foot_bodies[side];
        let v = self.point_jacobian(&self.data.xipos()[body], body) * SMatrix::<f64, NV, 1>::from_column_slice(qvel);
        [v[0], v[1], v[2]]
    }

    /// Translational Jacobian (world frame) of a world point moving with `body`.
    fn point_jacobian(&self, point: &[f64; 3], body: usize) -> FootJacobian {
        // mj_jac fills a row-major 3 × nv matrix.
        FootJacobian::from_row_slice(&self.data.jac(true, false, point, body).0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::test_sim;

    fn kin() -> Kinematics {
        let dir = std::env::var_os("CASSETTE_ASSETS")
            .map(std::path::PathBuf::from)
            .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into());
        Kinematics::load(&dir.join(crate::assets::MODEL_DIR)).unwrap()
    }

    /// The heel's derivatives from the closed loop equal the loop solve's central differences.
    #[test]
    fn heel_derivatives_match_the_loop_solve_s_differences() {
        let mut k = kin();
        let mut q = STANDING_QPOS;
        // A deflected, bent leg on each side.
        for (i, dq) in
            [(SPRING_QPOS[0], 0.03), (SPRING_QPOS[1], -0.05), (SPRING_QPOS[2], -0.02), (SPRING_QPOS[3], 0.04)]
        {
            q[i] += dq;
        }
        k.solve_heels(&mut q);
        k.update(&q);
        let dofs = [(13, 14), (26, 27)];
        let analytic = [0, 1].map(|side| k.heel_derivatives(side, dofs[side].0, dofs[side].1));
        let eps = 1e-5;
        for (col, pair) in [[SPRING_QPOS[0], SPRING_QPOS[2]], [SPRING_QPOS[1], SPRING_QPOS[3]]].iter().enumerate() {
            let (mut hi, mut lo) = (q, q);
            pair.iter().for_each(|&i| {
                hi[i] += eps;
                lo[i] -= eps;
            });
            k.solve_heels(&mut hi);
            k.solve_heels(&mut lo);
            for side in 0..2 {
                let numeric = (hi[HEEL_QPOS[side]] - lo[HEEL_QPOS[side]]) / (2.0 * eps);
                let a = analytic[side][col];
                assert!(
                    (a - numeric).abs() < 1e-5 * (1.0 + numeric.abs()),
                    "side {side} col {col}: {a} against {numeric}"
                );
                assert!(numeric.abs() > 0.01, "the heel moves with the leg: {numeric}");
            }
        }
    }

    #[test]
    fn rebuilt_configuration_puts_the_feet_where_the_simulator_has_them() {
        let mut sim = test_sim();
        let mut k = kin();
        assert_eq!((k.k_shin, k.k_heel), (1500.0, 1250.0));
        // Let the robot sag onto its springs for a moment so the springs deflect.
        let kp = [100.0, 100.0, 88.0, 96.0, 50.0, 100.0, 100.0, 88.0, 96.0, 50.0];
        let kd = kp.map(|p| p / 10.0);
        let target = MOTOR_QPOS.map(|i| STANDING_QPOS[i]);
        sim.step_pd(&target, &kp, &kd, 300);
        sim.forward();
        let (q, v) = (sim.qpos().to_vec(), sim.qvel().to_vec());
        let enc = Encoders {
            motor_pos: MOTOR_QPOS.map(|i| q[i]),
            motor_vel: MOTOR_QVEL.map(|i| v[i]),
            spring_pos: SPRING_QPOS.map(|i| q[i]),
            spring_vel: SPRING_QVEL.map(|i| v[i]),
        };
        let qk = k.configure([q[0], q[1], q[2]], [q[3], q[4], q[5], q[6]], &enc);
        for side in 0..2 {
            // The heel angle the rigid loop gives is near the simulator's: MuJoCo closes the loop
            // with a soft constraint, which sags by a few mm under load (about 0.02 rad here).
            let (ours, sims) = (qk[HEEL_QPOS[side]], q[HEEL_QPOS[side]]);
            assert!((ours - sims).abs() < 0.04, "side {side}: heel {ours} vs sim {sims}");
            let truth = sim.feet()[side];
            let p = k.foot_position(side);
            assert!((p[2] - truth.height).abs() < 2e-3, "side {side}: height {} vs {}", p[2], truth.height);
            let vel = k.foot_velocity(side, &Kinematics::velocity([v[0], v[1], v[2]], [v[3], v[4], v[5]], &enc));
            for a in 0..3 {
                assert!(
                    (vel[a] - truth.velocity[a]).abs() < 5e-3,
                    "side {side} axis {a}: {vel:?} vs {:?}",
                    truth.velocity
                );
            }
        }
    }
}
