//! The MuJoCo Cassie simulator: load the Menagerie model, reset to standing, step a PD loop,
//! push the pelvis, and read ground truth. This module holds the crate's only `unsafe` code.
pub mod cassie;
pub mod compiled;
pub mod math;
pub mod observe;

use cassette_data::error::{Error, Result};
use cassie::*;
use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::*;
use std::path::Path;

/// A foot's contact force and velocity, from the simulator (ground truth).
#[derive(Debug, Clone, Copy, Default)]
pub struct FootTruth {
    /// Magnitude of the total contact force on the foot (N).
    pub force: f64,
    /// World-frame linear velocity of the foot body origin (m/s).
    pub velocity: [f64; 3],
    /// World-frame height of the foot body origin (m).
    pub height: f64,
}

/// Why a simulation could not continue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    Ok,
    /// Pelvis below `FALL_HEIGHT`: a real fall, recorded as terminal.
    Fallen,
    /// NaN/inf in the state or a MuJoCo instability warning: never written to a dataset.
    Diverged,
}

/// What one physics step saw, for hardware-style logging: the state it started from (time, qpos,
/// qvel) and what MuJoCo's IMU sensors measured of that state during the step, plus the motor
/// torques it applied. MuJoCo adds no sensor noise; add it downstream.
pub struct StepSample<'a> {
    /// Simulation time of the state the step started from (s).
    pub time: f64,
    pub qpos: &'a [f64],
    pub qvel: &'a [f64],
    /// IMU site orientation, w first (the site is not rotated against the pelvis).
    pub imu_quat: [f64; 4],
    /// Gyro, IMU frame (rad/s).
    pub gyro: [f64; 3],
    /// Accelerometer specific force, IMU frame (m/s², +g on z when upright and still).
    pub accel: [f64; 3],
    /// Joint-side motor torque applied in this step: ctrl × gear (N·m).
    pub motor_torque: [f64; NU],
}

/// Called after each physics step of `step_pd_observed` / `step_pd_delayed_observed`.
pub type StepObserver<'o> = Option<&'o mut dyn FnMut(&StepSample<'_>)>;

/// sensordata addresses of the IMU sensors, and their saturation (the model's `cutoff`).
#[derive(Debug, Clone, Copy)]
pub struct ImuSensors {
    quat: usize,
    gyro: usize,
    accel: usize,
    /// |gyro| saturation per axis (rad/s), 0 = none.
    pub gyro_cutoff: f64,
    /// |accel| saturation per axis (m/s²), 0 = none.
    pub accel_cutoff: f64,
}

pub struct CassieSim {
    data: MjData<Box<MjModel>>,
    imu: ImuSensors,
    gear: [f64; NU],
    ctrl_limit: [f64; NU],
    pelvis_body: usize,
    foot_bodies: [usize; 2],
    /// Push force applied to the pelvis (world frame, N) while `push_steps_left > 0`.
    push: [f64; 3],
    push_steps_left: usize,
    /// The model's own dof damping, restored when a family does not replace it.
    default_damping: Vec<f64>,
    /// Motor-speed torque slope (ctrl units per rad/s of motor speed), from the actuator's
    /// no-load speed in `actuator_user[0]` (RPM): 2·ctrlmax / (rpm · 2π/60).
    torque_speed_slope: [f64; NU],
    /// Ring buffer of motor torques for the delayed loop; `delay_at` is the next slot.
    delay_buffer: Vec<[f64; NU]>,
    delay_at: usize,
    /// Motor-side speeds as MuJoCo computed them inside the last physics step (the state before
    /// it), which is what roadrunner's limit reads; kept so a `forward` between policy steps
    /// does not change them.
    last_motor_speed: [f64; NU],
}

impl CassieSim {
    /// Loads `scene.xml` from the agility_cassie folder of an asset directory.
    pub fn load(model_dir: &Path) -> Result<Self> {
        let scene = model_dir.join("scene.xml");
        if !scene.exists() {
            return Err(Error::MissingAsset { name: "agility_cassie/scene.xml".into(), dir: model_dir.to_path_buf() });
        }
        let model = compiled::load(&scene)?;
        let body = |name: &str| {
            model
                .name_to_id(MjtObjBase::mjOBJ_BODY, name)
                .ok_or_else(|| Error::invalid(&scene, "body", format!("no body named {name}")))
        };
        let pelvis_body = body("cassie-pelvis")?;
        let foot_bodies = [body("left-foot")?, body("right-foot")?];
        let (nq, nv, nu) = (model.ffi().nq as usize, model.ffi().nv as usize, model.ffi().nu as usize);
        if (nq, nv, nu) != (NQ, NV, NU) {
            return Err(Error::invalid(
                &scene,
                "dimensions",
                format!("nq/nv/nu = {nq}/{nv}/{nu}, expected {NQ}/{NV}/{NU}"),
            ));
        }
        let mut gear = [0.0; NU];
        let mut ctrl_limit = [0.0; NU];
        for i in 0..NU {
            gear[i] = model.actuator_gear()[i][0];
            ctrl_limit[i] = model.actuator_ctrlrange()[i][1];
        }
        let mut torque_speed_slope = [0.0; NU];
        if model.ffi().nuser_actuator < 1 {
            return Err(Error::invalid(
                &scene,
                "actuator user",
                "no motor speed limit (user=\"RPM\") on the actuators".to_string(),
            ));
        }
        for i in 0..NU {
            let rpm = model.actuator_user()[i * model.ffi().nuser_actuator as usize];
            if rpm.is_nan() || rpm <= 0.0 {
                return Err(Error::invalid(
                    &scene,
                    "actuator user",
                    format!("actuator {i}: motor speed limit {rpm} RPM, want > 0"),
                ));
            }
            torque_speed_slope[i] = 2.0 * ctrl_limit[i] / (rpm * 2.0 * std::f64::consts::PI / 60.0);
        }
        let sensor = |name: &str| -> Result<(usize, f64)> {
            let id = model.name_to_id(MjtObjBase::mjOBJ_SENSOR, name).ok_or_else(|| {
                Error::invalid(&scene, "sensor", format!("no sensor named {name} (the IMU of agility_cassie)"))
            })?;
            Ok((model.sensor_adr()[id] as usize, model.sensor_cutoff()[id]))
        };
        let (quat, _) = sensor("pelvis-orientation")?;
        let (gyro, gyro_cutoff) = sensor("pelvis-angular-velocity")?;
        let (accel, accel_cutoff) = sensor("pelvis-linear-acceleration")?;
        let imu = ImuSensors { quat, gyro, accel, gyro_cutoff, accel_cutoff };
        let default_damping = model.dof_damping().to_vec();
        let data = MjData::new(Box::new(model));
        let mut sim = CassieSim {
            data,
            imu,
            gear,
            ctrl_limit,
            pelvis_body,
            foot_bodies,
            push: [0.0; 3],
            push_steps_left: 0,
            default_damping,
            torque_speed_slope,
            delay_buffer: Vec::new(),
            delay_at: 0,
            last_motor_speed: [0.0; NU],
        };
        sim.reset_standing();
        Ok(sim)
    }

    /// The compiled model (e.g. for a separate kinematics of the same robot).
    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// Physics timestep (s).
    pub fn timestep(&self) -> f64 {
        self.data.model().ffi().opt.timestep
    }

    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    pub fn reset_standing(&mut self) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(&STANDING_QPOS);
        self.clear_push();
        self.clear_torque_delay();
        self.data.forward();
        self.last_motor_speed.copy_from_slice(self.data.actuator_velocity());
    }

    /// Sets the damping of the 10 motor dofs in the model (roadrunner's implicit D term), or with
    /// `None` restores the model's own damping. Call it before an episode of a family.
    pub fn set_motor_damping(&mut self, kd: Option<&[f64; NU]>) {
        // SAFETY: only damping values change; sizes, addresses and ids stay as compiled.
        let damping = unsafe { self.data.model_mut() }.dof_damping_mut();
        match kd {
            Some(kd) => {
                for i in 0..NU {
                    damping[MOTOR_QVEL[i]] = kd[i];
                }
            }
            None => damping.copy_from_slice(&self.default_damping),
        }
    }

    /// Damping of each dof in the model now.
    pub fn dof_damping(&self) -> &[f64] {
        self.data.model().dof_damping()
    }

    fn clear_torque_delay(&mut self) {
        self.delay_buffer.iter_mut().for_each(|t| *t = [0.0; NU]);
        self.delay_at = 0;
    }

    /// Sets the full state (e.g. from a recorded dataset) and recomputes derived quantities.
    pub fn set_state(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.last_motor_speed.copy_from_slice(self.data.actuator_velocity());
    }

    /// Starts a push on the pelvis: `force` (world frame, N) for `steps` physics steps.
    pub fn start_push(&mut self, force: [f64; 3], steps: usize) {
        self.push = force;
        self.push_steps_left = steps;
    }

    pub fn pushing(&self) -> bool {
        self.push_steps_left > 0
    }

    fn clear_push(&mut self) {
        self.push = [0.0; 3];
        self.push_steps_left = 0;
        for f in self.data.xfrc_applied_mut().iter_mut() {
            *f = [0.0; 6];
        }
    }

    /// Runs `steps` physics steps holding PD targets on the motors:
    /// torque = kp·(target − q) − kd·q̇, divided by the gear and clipped to the control range.
    pub fn step_pd(&mut self, target: &[f64; NU], kp: &[f64; NU], kd: &[f64; NU], steps: usize) {
        self.step_pd_observed(target, kp, kd, steps, None)
    }

    /// [`Self::step_pd`], calling `observer` after every physics step. Observing reads only: the
    /// trajectory is the same with and without it.
    pub fn step_pd_observed(
        &mut self,
        target: &[f64; NU],
        kp: &[f64; NU],
        kd: &[f64; NU],
        steps: usize,
        mut observer: StepObserver<'_>,
    ) {
        for _ in 0..steps {
            self.apply_push_force();
            let mut ctrl = [0.0; NU];
            {
                let (q, v) = (self.data.qpos(), self.data.qvel());
                for i in 0..NU {
                    let tau = kp[i] * (target[i] - q[MOTOR_QPOS[i]]) - kd[i] * v[MOTOR_QVEL[i]];
                    ctrl[i] = (tau / self.gear[i]).clamp(-self.ctrl_limit[i], self.ctrl_limit[i]);
                }
            }
            self.data.ctrl_mut().copy_from_slice(&ctrl);
            self.observed_step(&mut observer);
        }
    }

    /// Runs `steps` physics steps of roadrunner's motor loop: torque = kp·(target − q) (the D term
    /// is the model's motor damping, see `set_motor_damping`), divided by the gear, capped by the
    /// motor's speed-dependent limit clip(2·ctrlmax − slope·|ω_motor|, 0, ctrlmax) and by
    /// −ctrlmax below. Torques pass through roadrunner's ring buffer of `delay + 1` slots: the torque
    /// computed at physics step k drives step k + delay + 1 (zero torque before the buffer fills).
    pub fn step_pd_delayed(&mut self, target: &[f64; NU], kp: &[f64; NU], delay: usize, steps: usize) {
        self.step_pd_delayed_observed(target, kp, delay, steps, None)
    }

    /// [`Self::step_pd_delayed`], calling `observer` after every physics step.
    pub fn step_pd_delayed_observed(
        &mut self,
        target: &[f64; NU],
        kp: &[f64; NU],
        delay: usize,
        steps: usize,
        mut observer: StepObserver<'_>,
    ) {
        if self.delay_buffer.len() != delay + 1 {
            self.delay_buffer = vec![[0.0; NU]; delay + 1];
            self.delay_at = 0;
        }
        for _ in 0..steps {
            self.apply_push_force();
            let mut torque = [0.0; NU];
            {
                let q = self.data.qpos();
                // Motor-side speed one physics step old, as the roadrunner loop reads it.
                let w = &self.last_motor_speed;
                for i in 0..NU {
                    let limit = (2.0 * self.ctrl_limit[i] - self.torque_speed_slope[i] * w[i].abs())
                        .clamp(0.0, self.ctrl_limit[i]);
                    let tau = kp[i] * (target[i] - q[MOTOR_QPOS[i]]) / self.gear[i];
                    torque[i] = tau.min(limit).max(-self.ctrl_limit[i]);
                }
            }
            let applied = std::mem::replace(&mut self.delay_buffer[self.delay_at], torque);
            self.delay_at = (self.delay_at + 1) % self.delay_buffer.len();
            self.data.ctrl_mut().copy_from_slice(&applied);
            self.observed_step(&mut observer);
            self.last_motor_speed.copy_from_slice(self.data.actuator_velocity());
        }
    }

    /// One `mj_step`; with an observer, the state it started from is kept for the sample (the
    /// sensors MuJoCo computes inside the step describe that state, not the integrated one).
    fn observed_step(&mut self, observer: &mut StepObserver<'_>) {
        let Some(f) = observer.as_mut() else {
            self.data.step();
            return;
        };
        let time = self.time();
        let mut q = [0.0; NQ];
        let mut v = [0.0; NV];
        q.copy_from_slice(self.data.qpos());
        v.copy_from_slice(self.data.qvel());
        let mut motor_torque = [0.0; NU];
        for (i, c) in self.data.ctrl().iter().enumerate() {
            motor_torque[i] = c * self.gear[i];
        }
        self.data.step();
        let s = self.data.sensordata();
        let at = |a: usize, out: &mut [f64]| out.copy_from_slice(&s[a..a + out.len()]);
        let mut sample =
            StepSample { time, qpos: &q, qvel: &v, imu_quat: [0.0; 4], gyro: [0.0; 3], accel: [0.0; 3], motor_torque };
        at(self.imu.quat, &mut sample.imu_quat);
        at(self.imu.gyro, &mut sample.gyro);
        at(self.imu.accel, &mut sample.accel);
        f(&sample);
    }

    /// Gear ratio of each motor (joint-side torque = ctrl × gear).
    pub fn gear(&self) -> [f64; NU] {
        self.gear
    }

    /// The IMU sensors' addresses and saturation limits.
    pub fn imu_sensors(&self) -> ImuSensors {
        self.imu
    }

    fn apply_push_force(&mut self) {
        let push = if self.push_steps_left > 0 {
            self.push_steps_left -= 1;
            self.push
        } else {
            [0.0; 3]
        };
        self.data.xfrc_applied_mut()[self.pelvis_body] = [push[0], push[1], push[2], 0.0, 0.0, 0.0];
    }

    /// Raw stepping with a fixed control, the physics-only baseline for benchmarks.
    pub fn step_raw(&mut self, steps: usize) {
        for _ in 0..steps {
            self.data.step();
        }
    }

    /// Recomputes positions, contacts and sensors for the current state. `mj_step` leaves them
    /// describing the state before integration, so call this before reading feet or sensors.
    pub fn forward(&mut self) {
        self.data.forward();
    }

    /// Fall / divergence check on the current state.
    pub fn health(&self) -> Health {
        let d = self.data.ffi();
        let unstable = d.warning[MjtWarning::mjWARN_BADQACC as usize].number > 0
            || d.warning[MjtWarning::mjWARN_BADQPOS as usize].number > 0
            || d.warning[MjtWarning::mjWARN_BADQVEL as usize].number > 0;
        if unstable || !self.qpos().iter().chain(self.qvel()).all(|x| x.is_finite()) {
            Health::Diverged
        } else if self.qpos()[2] < FALL_HEIGHT {
            Health::Fallen
        } else {
            Health::Ok
        }
    }

    /// Foot contact forces, velocities and heights (call `forward` first).
    pub fn feet(&self) -> [FootTruth; 2] {
        let m = self.data.model();
        let d = &self.data;
        let geom_body = m.geom_bodyid();
        let mut out = [FootTruth::default(); 2];
        let mut force = [[0.0f64; 3]; 2];
        for (c, contact) in d.contact().iter().enumerate() {
            for (side, &foot) in self.foot_bodies.iter().enumerate() {
                let g1 = geom_body[contact.geom[0] as usize] as usize;
                let g2 = geom_body[contact.geom[1] as usize] as usize;
                if g1 == foot || g2 == foot {
                    let mut f = [0.0f64; 6];
                    // SAFETY: model and data are valid and `c < ncon`.
                    unsafe { mujoco_c::mj_contactForce(m.ffi(), d.ffi(), c as i32, &mut f) };
                    // Contact frame rows are the normal and two tangents; rotate into the world.
                    let fr = &contact.frame;
                    for k in 0..3 {
                        force[side][k] += fr[k] * f[0] + fr[3 + k] * f[1] + fr[6 + k] * f[2];
                    }
                }
            }
        }
        for side in 0..2 {
            let mut vel = [0.0f64; 6];
            // SAFETY: valid model/data and an existing body id.
            unsafe {
                mujoco_c::mj_objectVelocity(
                    m.ffi(),
                    d.ffi(),
                    MjtObjBase::mjOBJ_BODY as i32,
                    self.foot_bodies[side] as i32,
                    &mut vel,
                    0,
                )
            };
            let f = force[side];
            out[side] = FootTruth {
                force: (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt(),
                velocity: [vel[3], vel[4], vel[5]],
                height: d.xpos()[self.foot_bodies[side]][2],
            };
        }
        out
    }

    /// Joint range (rad) of each motor's joint, in motor order: the bounds a PD target can reach.
    pub fn motor_ranges(&self) -> [[f64; 2]; NU] {
        let m = self.data.model();
        let mut out = [[0.0; 2]; NU];
        for (i, r) in out.iter_mut().enumerate() {
            let joint = m.actuator_trnid()[i][0] as usize;
            *r = m.jnt_range()[joint];
        }
        out
    }

    /// Peak joint torque (N·m) of each motor: ctrl limit × gear.
    pub fn motor_torque_limits(&self) -> [f64; NU] {
        std::array::from_fn(|i| self.ctrl_limit[i] * self.gear[i])
    }

    /// The model's sensor array (IMU quaternion, gyro, accelerometer, ... ; call `forward` first).
    pub fn sensordata(&self) -> &[f64] {
        self.data.sensordata()
    }
}

/// The simulator on the test asset directory ($CASSETTE_ASSETS, else ../shared/assets).
#[cfg(test)]
pub(crate) fn test_sim() -> CassieSim {
    let dir = std::env::var_os("CASSETTE_ASSETS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/assets").into());
    CassieSim::load(&dir.join(crate::assets::MODEL_DIR)).unwrap()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn loads_at_2khz_and_stands_on_both_feet() {
        let sim = test_sim();
        assert_eq!(sim.timestep(), 0.0005);
        assert_eq!(sim.qpos()[2], 1.01);
        assert_eq!(sim.health(), Health::Ok);
    }

    #[test]
    fn without_control_it_falls_and_the_fall_is_detected() {
        let mut sim = test_sim();
        let zero = [0.0; NU];
        let mut fell_at = None;
        for i in 0..4000 {
            sim.step_pd(&zero, &zero, &zero, 1);
            if sim.health() == Health::Fallen {
                fell_at = Some(i);
                break;
            }
        }
        assert!(fell_at.is_some(), "an uncontrolled Cassie must fall within 2 s");
    }

    #[test]
    fn feet_carry_the_weight_when_standing() {
        let mut sim = test_sim();
        // Hold the standing pose with PD for 0.5 s, then the feet should carry ~ m·g = 327 N.
        let mut target = [0.0; NU];
        for i in 0..NU {
            target[i] = STANDING_QPOS[MOTOR_QPOS[i]];
        }
        let kp = [100.0, 100.0, 88.0, 96.0, 50.0, 100.0, 100.0, 88.0, 96.0, 50.0];
        let kd = [10.0, 10.0, 8.0, 9.6, 5.0, 10.0, 10.0, 8.0, 9.6, 5.0];
        sim.step_pd(&target, &kp, &kd, 200);
        sim.forward();
        let feet = sim.feet();
        let total = feet[0].force + feet[1].force;
        assert!(total > 150.0 && total < 700.0, "foot forces {feet:?}");
    }

    #[test]
    fn motor_damping_is_set_and_restored() {
        let mut sim = test_sim();
        let before = sim.dof_damping().to_vec();
        let kd = [8.0, 8.0, 10.0, 10.0, 5.0, 8.0, 8.0, 10.0, 10.0, 5.0];
        sim.set_motor_damping(Some(&kd));
        for i in 0..NV {
            let want = MOTOR_QVEL.iter().position(|&m| m == i).map_or(before[i], |k| kd[k]);
            assert_eq!(sim.dof_damping()[i], want, "dof {i}");
        }
        sim.set_motor_damping(None);
        assert_eq!(sim.dof_damping(), &before[..]);
    }

    #[test]
    fn delayed_torque_arrives_after_the_buffer_and_respects_limits() {
        let mut sim = test_sim();
        // Targets far above the pose saturate every motor positively.
        let target = [3.0; NU];
        let kp = [80.0, 80.0, 110.0, 110.0, 50.0, 80.0, 80.0, 110.0, 110.0, 50.0];
        for step in 0..10 {
            sim.step_pd_delayed(&target, &kp, 6, 1);
            let ctrl = sim.data.ctrl();
            if step < 7 {
                assert!(ctrl.iter().all(|&c| c == 0.0), "step {step}: {ctrl:?}");
            } else {
                for i in 0..NU {
                    assert!(ctrl[i] > 0.0 && ctrl[i] <= sim.ctrl_limit[i], "step {step} motor {i}: {}", ctrl[i]);
                }
            }
        }
        // A new episode starts with an empty buffer.
        sim.reset_standing();
        sim.step_pd_delayed(&target, &kp, 6, 1);
        assert!(sim.data.ctrl().iter().all(|&c| c == 0.0));
    }

    #[test]
    fn nan_state_is_diverged_not_fallen() {
        let mut sim = test_sim();
        let mut q = STANDING_QPOS;
        q[10] = f64::NAN;
        sim.set_state(&q, &[0.0; NV]);
        assert_eq!(sim.health(), Health::Diverged);
    }
}
