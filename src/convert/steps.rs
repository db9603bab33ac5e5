//! One log file → its control steps, streamed message by message.
//!
//! Each `/action` message is a control step at its stamp; every sensor stream is resampled onto
//! those stamps (see `resample`). A step is emitted as soon as every stream has data at or past
//! it, or when a stream has fallen `HORIZON_S` behind the others (it is then closed with its last
//! value, counted as stale). At the end of the file one more sensor-only step is emitted one
//! control period after the last action (the state that action led to), if the sensors reach it.
//! Memory: `window` samples per stream and the steps still waiting, whatever the file size.
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::Path;

use super::recipe::{ConvertRecipe, PelvisSource};
use super::resample::{Interp, Lookup, Stream};
use cassette_data::error::{Error, Result};
use cassette_mcap::{FieldReader, LogMessage, LogReader, ReadOptions};
use cassette_sim::estimate::inekf::InEkfCounts;
use cassette_sim::estimate::onboard::OnboardInEkf;
use cassette_sim::estimate::{AccelerationIntegral, Encoders, world_acceleration};

/// A stream that trails the newest stamp by more than this is closed for the waiting steps.
pub const HORIZON_S: f64 = 0.25;

/// Sensor streams, in [`Step::stale`] order.
pub const STREAMS: [&str; 4] = ["imu", "joints", "state", "command"];
const IMU: usize = 0;
const JOINTS: usize = 1;
const STATE: usize = 2;
const COMMAND: usize = 3;
/// Index of the action in [`Step::non_finite`], after the sensor streams.
pub const ACTION: usize = 4;

/// One control step's resampled measurements.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// Stamp (s, the log's clock).
    pub time: f64,
    /// The action taken at this step; None for the closing sensor-only step.
    pub action: Option<Vec<f64>>,
    /// Speed (m/s) and turn rate (rad/s) in effect.
    pub command: [f64; 2],
    /// IMU: orientation (x, y, z, w), gyro (3), accelerometer (3), then the running integral of
    /// the world-frame acceleration (3; differences over a step give its mean acceleration).
    pub imu: [f64; 13],
    /// Joint positions (14, the recipe's name order), then velocities (14).
    pub joints: [f64; 28],
    /// State estimate: position (3), orientation (x, y, z, w), linear velocity (3, recipe frame).
    pub state: Option<[f64; 10]>,
    /// Per stream in [`STREAMS`] order: the value was stale or missing here.
    pub stale: [bool; 4],
    /// Per stream, then the action ([`ACTION`]): the step lies in a gap longer than `max_gap_s`
    /// filled by non-finite samples (its value is unknown, not stale), or its action holds NaN or
    /// an infinity (never interpolated: any such action).
    pub non_finite: [bool; 5],
    /// The stamp of the last finite sample (or action) before that gap, when there is one.
    pub non_finite_since: Option<f64>,
}

/// Counts a file's read produced.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FileCounts {
    pub messages: u64,
    pub bytes: u64,
    /// Messages skipped with `--skip-bad` (undecodable, bad chunks), with the first reasons.
    pub skipped: u64,
    pub problems: Vec<String>,
    /// Per stream: control steps whose value was stale or missing.
    pub stale: BTreeMap<String, u64>,
    /// Samples that arrived out of stamp order (reordered) or too late to use (dropped).
    pub reordered: u64,
    pub too_late: u64,
    pub truncated: Option<String>,
    /// Per stream: samples holding NaN or an infinity (never used as values).
    pub non_finite_samples: BTreeMap<String, u64>,
    /// The on-board filter's, when it ran (`pelvis = "inekf"` on a log without a state topic).
    #[serde(default, skip_serializing_if = "InEkfCounts::is_clean")]
    pub filter: InEkfCounts,
}

/// What one message carries: a sample of one of the sensor streams, or the action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    Imu,
    Joints,
    State,
    Command,
    Action,
}

impl Kind {
    fn of_stream(stream: usize) -> Kind {
        match stream {
            IMU => Kind::Imu,
            JOINTS => Kind::Joints,
            STATE => Kind::State,
            COMMAND => Kind::Command,
            _ => unreachable!("sensor roles are made for the four streams only"),
        }
    }
}

enum Role {
    Sensor(usize, FieldReader),
    Action(FieldReader),
    /// Joint states before the first message told us the name order.
    JointsUnmapped,
    Ignored,
}

pub struct FileSteps {
    reader: LogReader,
    recipe: ConvertRecipe,
    roles: HashMap<u16, Role>,
    joint_order: Option<Vec<usize>>,
    streams: [Stream; 4],
    /// Whether each stream is expected in this file (its topic is declared).
    expected: [bool; 4],
    pending: VecDeque<(f64, Vec<f64>)>,
    cols: Vec<Vec<f64>>,
    /// The world-frame acceleration integral over the /imu samples so far.
    acc: AccelerationIntegral,
    control_dt: f64,
    /// Seconds subtracted from state-estimate stamps (the estimator's lag).
    state_lag: f64,
    /// A log without a state estimate under `pelvis = "inekf"`: the invariant EKF run over its
    /// IMU and encoder messages in log order, as a robot runs it, feeds the state stream (its
    /// position and body-frame velocity, with the last IMU orientation, w-first).
    onboard: Option<OnboardInEkf>,
    onboard_started: bool,
    last_imu_orientation: Option<[f64; 4]>,
    last_action: Option<f64>,
    /// Stamp of the last action with finite values, and how many were not finite.
    last_finite_action: Option<f64>,
    non_finite_actions: u64,
    counts: FileCounts,
    skip_bad: bool,
    ended: bool,
    closed: bool,
    out: VecDeque<Step>,
}

impl FileSteps {
    pub fn open(
        path: &Path,
        recipe: &ConvertRecipe,
        control_dt: f64,
        state_lag: f64,
        skip_bad: bool,
        onboard: Option<OnboardInEkf>,
    ) -> Result<FileSteps> {
        let reader = ReadOptions::new().skip_bad(skip_bad).open(path)?;
        let r = &recipe.resample;
        let interp = r.method.interp();
        let streams = [
            Stream::new(13, interp, vec![0], r.window, r.max_gap_s),
            Stream::new(28, interp, vec![], r.window, r.max_gap_s),
            Stream::new(10, interp, vec![3], r.window, r.max_gap_s),
            Stream::new(2, Interp::Hold, vec![], r.window, r.max_gap_s),
        ];
        let mut expected =
            [true, true, recipe.topics.state.is_some() && recipe.estimate.pelvis != PelvisSource::Estimate, true];
        // A summary that lists every channel: a topic the recipe needs and the log lacks is
        // refused before any work (otherwise `close` finds it at the end of the file).
        if reader.knows_all_channels() {
            let topics: Vec<String> = reader.channels().map(|c| c.topic.clone()).collect();
            let t = &recipe.topics;
            let names =
                [&t.imu.topic, &t.joints.topic, t.state.as_ref().map_or(&t.imu.topic, |s| &s.topic), &t.command.topic];
            for i in 0..4 {
                expected[i] &= topics.contains(names[i]);
            }
            let required =
                [(IMU, "topics.imu.topic"), (JOINTS, "topics.joints.topic"), (COMMAND, "topics.command.topic")];
            for (i, key) in required {
                let defaulted = i == COMMAND && t.command.default.is_some();
                if !expected[i] && !defaulted {
                    return Err(missing_topic(&reader, key, names[i], i == COMMAND));
                }
            }
            if !topics.contains(&t.action.topic) {
                return Err(missing_topic(&reader, "topics.action.topic", &t.action.topic, false));
            }
        }
        // Without the robot's own estimate, the on-board filter's takes its place.
        let onboard = onboard.filter(|_| !expected[STATE]);
        expected[STATE] |= onboard.is_some();
        Ok(FileSteps {
            onboard,
            onboard_started: false,
            last_imu_orientation: None,
            reader,
            recipe: recipe.clone(),
            roles: HashMap::new(),
            joint_order: None,
            streams,
            expected,
            pending: VecDeque::new(),
            cols: Vec::new(),
            acc: AccelerationIntegral::default(),
            control_dt,
            state_lag,
            last_action: None,
            last_finite_action: None,
            non_finite_actions: 0,
            counts: FileCounts::default(),
            skip_bad,
            ended: false,
            closed: false,
            out: VecDeque::new(),
        })
    }

    pub fn reader(&self) -> &LogReader {
        &self.reader
    }

    /// Counts so far (complete once `next` returned None).
    pub fn counts(&self) -> FileCounts {
        let mut c = self.counts.clone();
        let s = self.reader.summary();
        c.messages = s.messages;
        c.bytes = s.bytes;
        c.skipped += s.skipped;
        c.problems.extend(s.problems.iter().cloned());
        c.truncated = s.truncated.clone();
        c.reordered = self.streams.iter().map(|s| s.reordered).sum();
        c.too_late = self.streams.iter().map(|s| s.too_late).sum();
        for (name, s) in STREAMS.iter().zip(&self.streams).filter(|(_, s)| s.non_finite > 0) {
            c.non_finite_samples.insert(name.to_string(), s.non_finite);
        }
        if self.non_finite_actions > 0 {
            c.non_finite_samples.insert("action".to_string(), self.non_finite_actions);
        }
        if let Some(o) = &self.onboard {
            c.filter = o.counts();
        }
        c
    }

    /// Whether the file has the robot's own pelvis estimate.
    pub fn has_state(&self) -> bool {
        self.expected[STATE] && self.onboard.is_none()
    }

    /// The next control step, or the error that stops this file.
    pub fn next_step(&mut self) -> Option<Result<Step>> {
        loop {
            if let Some(s) = self.out.pop_front() {
                return Some(Ok(s));
            }
            if self.closed {
                return None;
            }
            if self.ended {
                if let Err(e) = self.close() {
                    self.closed = true;
                    return Some(Err(e));
                }
                self.closed = true;
                continue;
            }
            match self.reader.next_message() {
                None => self.ended = true,
                Some(Err(e)) => {
                    self.closed = true;
                    return Some(Err(e.into()));
                }
                Some(Ok(m)) => {
                    if let Err(e) = self.take(&m) {
                        if !self.skip_bad || !matches!(e, Error::BadMessage { .. }) {
                            self.closed = true;
                            return Some(Err(e));
                        }
                        self.counts.skipped += 1;
                        if self.counts.problems.len() < cassette_mcap::reader::MAX_PROBLEMS {
                            self.counts.problems.push(e.to_string());
                        }
                    }
                    self.resolve(false);
                }
            }
        }
    }

    fn role_for(&mut self, m: &LogMessage) -> Result<()> {
        let t = &self.recipe.topics;
        let topic = m.channel.topic.as_str();
        let fields = |reader: &mut LogReader, paths: &[&str]| -> Result<FieldReader> {
            let path = reader.path().to_path_buf();
            let dec = reader.decoder(&m.channel)?;
            dec.fields(paths).map_err(|source| Error::FieldPath {
                path,
                topic: topic.to_string(),
                source: Box::new(source),
            })
        };
        let role = if topic == t.imu.topic {
            let i = &t.imu;
            Role::Sensor(
                IMU,
                fields(&mut self.reader, &[&i.stamp, &i.orientation, &i.angular_velocity, &i.linear_acceleration])?,
            )
        } else if topic == t.joints.topic {
            Role::JointsUnmapped
        } else if let Some(s) =
            t.state.as_ref().filter(|s| s.topic == topic && self.recipe.estimate.pelvis != PelvisSource::Estimate)
        {
            self.expected[STATE] = true;
            Role::Sensor(STATE, fields(&mut self.reader, &[&s.stamp, &s.position, &s.orientation, &s.linear_velocity])?)
        } else if topic == t.command.topic {
            Role::Sensor(
                COMMAND,
                fields(&mut self.reader, &[&t.command.stamp, &t.command.speed, &t.command.turn_rate])?,
            )
        } else if topic == t.action.topic {
            Role::Action(fields(&mut self.reader, &[&t.action.stamp, &t.action.action])?)
        } else {
            Role::Ignored
        };
        self.roles.insert(m.channel.id, role);
        Ok(())
    }

    /// Maps the joint names of the first joint-state message onto the recipe's order.
    fn map_joints(&mut self, m: &LogMessage) -> Result<()> {
        let j = self.recipe.topics.joints.clone();
        let decoded = self.reader.decoder(&m.channel)?.decode(&m.data);
        let value = decoded.map_err(|e| self.reader.bad_message(m, e.to_string()))?;
        let names: Vec<String> = match value.get(&j.names_field) {
            Some(cassette_mcap::Value::Array(items)) => {
                items.iter().map(|v| v.as_str().unwrap_or_default().to_string()).collect()
            }
            _ => {
                return Err(self
                    .reader
                    .bad_message(
                        m,
                        format!("field {} is not a string array (topics.joints.names_field)", j.names_field),
                    )
                    .into());
            }
        };
        let mut order = Vec::with_capacity(14);
        for want in &j.names {
            match names.iter().position(|n| n == want) {
                Some(i) => order.push(i),
                None => {
                    return Err(Error::invalid(
                        self.reader.path(),
                        format!("topic {}", j.topic),
                        format!(
                            "has no joint named {want:?} (it names {}); fix topics.joints.names in the recipe",
                            names.join(", ")
                        ),
                    ));
                }
            }
        }
        self.joint_order = Some(order);
        let path = self.reader.path().to_path_buf();
        let fields = self.reader.decoder(&m.channel)?.fields(&[&j.stamp, &j.position, &j.velocity]);
        let reader =
            fields.map_err(|source| Error::FieldPath { path, topic: j.topic.clone(), source: Box::new(source) })?;
        self.roles.insert(m.channel.id, Role::Sensor(JOINTS, reader));
        Ok(())
    }

    fn take(&mut self, m: &LogMessage) -> Result<()> {
        if !self.roles.contains_key(&m.channel.id) {
            self.role_for(m)?;
        }
        if matches!(self.roles.get(&m.channel.id), Some(Role::JointsUnmapped)) {
            self.map_joints(m)?;
        }
        let (kind, reader) = match self.roles.get(&m.channel.id) {
            Some(Role::Sensor(k, r)) => (Kind::of_stream(*k), r),
            Some(Role::Action(r)) => (Kind::Action, r),
            _ => return Ok(()),
        };
        let n = reader_len(reader);
        self.cols.resize_with(n, Vec::new);
        self.cols.iter_mut().for_each(Vec::clear);
        reader.extract(&m.data, &mut self.cols).map_err(|e| self.reader.bad_message(m, e.to_string()))?;
        let want: &[usize] = match kind {
            Kind::Imu => &[1, 4, 3, 3],
            Kind::State => &[1, 3, 4, 3],
            Kind::Command => &[1, 1, 1],
            Kind::Joints => &[1, 0, 0],
            Kind::Action => &[1, 0],
        };
        for (i, (&w, col)) in want.iter().zip(&self.cols).enumerate() {
            if w > 0 && col.len() != w {
                let field = self.field_name(kind, i);
                return Err(self
                    .reader
                    .bad_message(m, format!("field {field} has {} numbers, expected {w}", col.len()))
                    .into());
            }
        }
        let t = self.cols[0][0];
        if !t.is_finite() {
            return Err(self.reader.bad_message(m, format!("stamp is {t}")).into());
        }
        if let Some(stream) = self.non_finite_stream(kind) {
            let lag = if stream == STATE { self.state_lag } else { 0.0 };
            self.streams[stream].push_non_finite(t - lag);
            return Ok(());
        }
        self.store(kind, t, m)
    }

    /// Adds the extracted message (`cols`) at stamp `t` to its stream, or as a control step.
    fn store(&mut self, kind: Kind, t: f64, m: &LogMessage) -> Result<()> {
        match kind {
            Kind::Action => {
                let action = std::mem::take(&mut self.cols[1]);
                if self.last_action.is_some_and(|l| t <= l) {
                    return Err(self
                        .reader
                        .bad_message(m, format!("action stamp {t} does not advance past the previous one"))
                        .into());
                }
                self.last_action = Some(t);
                self.pending.push_back((t, action));
            }
            Kind::Imu => {
                let mut v = Vec::with_capacity(13);
                self.cols[1..].iter().for_each(|c| v.extend_from_slice(c));
                let q = [v[3], v[0], v[1], v[2]];
                let integral = self.acc.add(t, world_acceleration(q, [v[7], v[8], v[9]]));
                if let Some(o) = &mut self.onboard {
                    o.imu(t, [v[4], v[5], v[6]], [v[7], v[8], v[9]]);
                    self.last_imu_orientation = Some(q);
                }
                v.extend_from_slice(&integral);
                self.streams[IMU].push(t, v);
            }
            Kind::Joints => {
                let order = self.joint_order.as_ref().expect("mapped before extraction");
                let (pos, vel) = (&self.cols[1], &self.cols[2]);
                if let Some(&i) = order.iter().find(|&&i| i >= pos.len() || i >= vel.len()) {
                    return Err(self
                        .reader
                        .bad_message(
                            m,
                            format!("joint {i} has no position/velocity ({} / {} values)", pos.len(), vel.len()),
                        )
                        .into());
                }
                let v: Vec<f64> = order.iter().map(|&i| pos[i]).chain(order.iter().map(|&i| vel[i])).collect();
                if let (Some(o), Some(q)) = (&mut self.onboard, self.last_imu_orientation) {
                    let enc = Encoders::from_joint_states(&v[..14], &v[14..]);
                    if !std::mem::replace(&mut self.onboard_started, true) {
                        o.initialise_standing(q, &enc);
                    }
                    o.encoders(t, &enc);
                    // The filter's yaw is unobservable and drifts its own way; the log's IMU
                    // attitude stays the pose's orientation, the velocity is in the body frame,
                    // and the height is the stance feet's (the filter's z drifts slowly).
                    let s = o.state();
                    let mut state = vec![s.position[0], s.position[1], s.stance_height];
                    state.extend_from_slice(&[q[1], q[2], q[3], q[0]]);
                    state.extend_from_slice(&s.velocity_body);
                    self.streams[STATE].push(t, state);
                }
                self.streams[JOINTS].push(t, v);
            }
            Kind::State => {
                let mut v = Vec::with_capacity(10);
                self.cols[1..].iter().for_each(|c| v.extend_from_slice(c));
                self.streams[STATE].push(t - self.state_lag, v);
            }
            Kind::Command => {
                let v = vec![self.cols[1][0], self.cols[2][0]];
                self.streams[COMMAND].push(t, v);
            }
        }
        Ok(())
    }

    /// The sensor stream of a sample holding NaN or an infinity in a value the converter uses.
    fn non_finite_stream(&self, kind: Kind) -> Option<usize> {
        let finite = |c: &[Vec<f64>]| c.iter().flatten().all(|x| x.is_finite());
        let (stream, ok) = match kind {
            Kind::Imu => (IMU, finite(&self.cols[1..])),
            Kind::State => (STATE, finite(&self.cols[1..])),
            Kind::Command => (COMMAND, finite(&self.cols[1..])),
            Kind::Joints => {
                let order = self.joint_order.as_ref().expect("mapped before extraction");
                let used = |c: &Vec<f64>| order.iter().all(|&i| c.get(i).is_none_or(|x| x.is_finite()));
                (JOINTS, used(&self.cols[1]) && used(&self.cols[2]))
            }
            Kind::Action => return None,
        };
        (!ok).then_some(stream)
    }

    fn field_name(&self, kind: Kind, i: usize) -> String {
        let t = &self.recipe.topics;
        let names: Vec<&str> = match kind {
            Kind::Imu => vec![&t.imu.stamp, &t.imu.orientation, &t.imu.angular_velocity, &t.imu.linear_acceleration],
            Kind::State => {
                t.state.as_ref().map_or(vec![], |s| vec![&s.stamp, &s.position, &s.orientation, &s.linear_velocity])
            }
            Kind::Command => vec![&t.command.stamp, &t.command.speed, &t.command.turn_rate],
            Kind::Joints => vec![&t.joints.stamp],
            Kind::Action => vec![&t.action.stamp],
        };
        names.get(i).map_or_else(|| format!("#{i}"), |s| s.to_string())
    }

    /// Emits waiting steps that every stream can answer (all of them when `closing`).
    fn resolve(&mut self, closing: bool) {
        let newest = self.streams.iter().filter_map(Stream::latest).fold(f64::NEG_INFINITY, f64::max);
        while let Some((t, _)) = self.pending.front() {
            let t = *t;
            let forced = closing || newest - t > HORIZON_S;
            let Some(found) = self.look_up(t, forced) else { return };
            let (t, action) = self.pending.pop_front().expect("front exists");
            self.emit(t, Some(action), found);
            for s in &mut self.streams {
                s.forget_before(t);
            }
        }
    }

    /// Every expected stream's value at `t`; None while one of them cannot answer yet.
    fn look_up(&self, t: f64, forced: bool) -> Option<Found> {
        let mut f = Found::default();
        for i in (0..4).filter(|&i| self.expected[i]) {
            match self.streams[i].at(t, forced) {
                Lookup::Pending => return None,
                Lookup::Missing if !forced => return None,
                Lookup::Missing => f.stale[i] = true,
                Lookup::NonFinite { since } => {
                    f.non_finite[i] = true;
                    f.since = f.since.or(since);
                }
                Lookup::Value { values: v, stale: s } => {
                    f.values[i] = Some(v);
                    f.stale[i] = s;
                }
            }
        }
        Some(f)
    }

    fn emit(&mut self, t: f64, action: Option<Vec<f64>>, found: Found) {
        let Found { values, stale, non_finite: sensors, mut since } = found;
        let mut non_finite = [sensors[0], sensors[1], sensors[2], sensors[3], false];
        match &action {
            Some(a) if !a.iter().all(|x| x.is_finite()) => {
                non_finite[ACTION] = true;
                self.non_finite_actions += 1;
                if !sensors.iter().any(|&x| x) {
                    since = self.last_finite_action;
                }
            }
            Some(_) => self.last_finite_action = Some(t),
            None => {}
        }
        let unknown = non_finite.iter().any(|&x| x);
        for (i, s) in stale.iter().enumerate() {
            if *s && !unknown {
                *self.counts.stale.entry(STREAMS[i].to_string()).or_default() += 1;
            }
        }
        let arr = |v: &Option<Vec<f64>>, n: usize| v.clone().unwrap_or_else(|| vec![f64::NAN; n]);
        let imu = arr(&values[IMU], 13);
        let joints = arr(&values[JOINTS], 28);
        // Only a recipe's explicit default stands in for a log without commands (`close` and
        // `open` refuse the rest); a missing value inside the log is counted stale above.
        let fallback = self.recipe.topics.command.default.unwrap_or([0.0, 0.0]);
        let command = values[COMMAND].clone().unwrap_or_else(|| fallback.to_vec());
        self.out.push_back(Step {
            time: t,
            action,
            command: [command[0], command[1]],
            imu: imu.try_into().expect("13 values"),
            joints: joints.try_into().expect("28 values"),
            state: values[STATE].clone().map(|v| v.try_into().expect("10 values")),
            stale,
            non_finite,
            non_finite_since: since,
        });
    }

    /// End of file: flush the waiting steps, then the closing sensor-only step.
    fn close(&mut self) -> Result<()> {
        for (i, topic) in [(IMU, &self.recipe.topics.imu.topic), (JOINTS, &self.recipe.topics.joints.topic)] {
            if self.streams[i].latest().is_none() {
                return Err(Error::invalid(
                    self.reader.path(),
                    format!("topic {topic}"),
                    "has no messages; every log needs IMU and joint states (see the recipe's [topics])",
                ));
            }
        }
        let command = &self.recipe.topics.command;
        if self.expected[COMMAND] && self.streams[COMMAND].latest().is_none() && command.default.is_none() {
            return Err(missing_topic(&self.reader, "topics.command.topic", &command.topic, true));
        }
        if self.last_action.is_none() {
            let topic = &self.recipe.topics.action.topic;
            return Err(Error::invalid(
                self.reader.path(),
                format!("topic {topic}"),
                "has no messages; the action stamps define the control steps",
            ));
        }
        self.resolve(true);
        let t = self.last_action.expect("checked") + self.control_dt;
        // The final state only if the sensors really reach it (within the gap limit).
        let reach = self.recipe.resample.max_gap_s;
        if [IMU, JOINTS].iter().all(|&i| self.streams[i].latest().is_some_and(|l| l >= t - reach)) {
            let found = self.look_up(t, true).expect("a forced look-up always answers");
            self.emit(t, None, found);
        }
        Ok(())
    }
}

/// A topic the recipe names (at `key`) that the log lacks, with what the log holds instead.
fn missing_topic(reader: &LogReader, key: &str, topic: &str, has_default: bool) -> Error {
    let mut holds: Vec<String> = reader
        .channels()
        .map(|c| if c.schema_name.is_empty() { c.topic.clone() } else { format!("{} ({})", c.topic, c.schema_name) })
        .collect();
    holds.sort();
    holds.dedup();
    let holds = if holds.is_empty() { "no channels".to_string() } else { holds.join(", ") };
    let fix = if has_default {
        "; fix the recipe, or set topics.command.default = [speed, turn_rate] to convert it without commands"
    } else {
        "; fix the recipe"
    };
    Error::invalid(
        reader.path(),
        key,
        format!("names {topic}, which this log has no messages on (it holds: {holds}){fix}"),
    )
}

/// One control time's values from every stream, and how each was found.
#[derive(Default)]
struct Found {
    values: [Option<Vec<f64>>; 4],
    stale: [bool; 4],
    non_finite: [bool; 4],
    since: Option<f64>,
}

fn reader_len(r: &FieldReader) -> usize {
    r.len()
}
