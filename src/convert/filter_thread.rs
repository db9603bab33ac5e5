//! The on-board filter of a log without a state estimate, on a thread of its own: the converter
//! sends it the log's IMU and joint samples in log order and reads its states back, so the
//! filter runs beside decoding instead of after it (convert works one log at a time, and the
//! second core would otherwise be idle). The states are the ones the filter gives on the
//! converter's own thread, sample for sample: only when they arrive differs, and the converter
//! waits for all of them wherever that could change a step (a step forced out past the horizon,
//! the end of the log).
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::thread::JoinHandle;

use cassette_sim::estimate::Encoders;
use cassette_sim::estimate::inekf::InEkfCounts;
use cassette_sim::estimate::onboard::OnboardInEkf;

/// Samples in flight before the converter waits for the filter (a few seconds of a 2 kHz log).
const QUEUE: usize = 8192;

enum Sample {
    Imu {
        t: f64,
        gyro: [f64; 3],
        accel: [f64; 3],
    },
    /// The encoders at `t` and the log's last IMU orientation (w-first) before them.
    Joints {
        t: f64,
        encoders: Encoders,
        orientation: [f64; 4],
    },
}

/// One sample through the filter; a joint sample gives the state the converter reads.
fn filtered(filter: &mut OnboardInEkf, started: &mut bool, sample: Sample) -> Option<(f64, Vec<f64>)> {
    match sample {
        Sample::Imu { t, gyro, accel } => {
            filter.imu(t, gyro, accel);
            None
        }
        Sample::Joints { t, encoders, orientation: q } => {
            if !std::mem::replace(started, true) {
                filter.initialise_standing(q, &encoders);
            }
            filter.encoders(t, &encoders);
            // The filter's yaw is unobservable and drifts its own way; the log's IMU attitude
            // stays the pose's orientation, the velocity is in the body frame, and the height is
            // the stance feet's (the filter's z drifts slowly).
            let s = filter.state();
            let mut state = vec![s.position[0], s.position[1], s.stance_height];
            state.extend_from_slice(&[q[1], q[2], q[3], q[0]]);
            state.extend_from_slice(&s.velocity_body);
            Some((t, state))
        }
    }
}

pub struct FilterThread {
    /// The filter itself when it runs on the converter's thread (`inline`), each sample
    /// filtered as it is sent.
    inline: Option<(OnboardInEkf, bool)>,
    to: Option<SyncSender<Sample>>,
    from: Receiver<(f64, Vec<f64>)>,
    /// Joint samples sent, and states received (one per joint sample).
    sent: u64,
    received: u64,
    /// States taken off the channel while the converter waited to send, not yet given out.
    pending: Vec<(f64, Vec<f64>)>,
    worker: Option<JoinHandle<InEkfCounts>>,
    counts: InEkfCounts,
}

impl FilterThread {
    pub fn start(mut filter: OnboardInEkf) -> FilterThread {
        let (to, samples) = sync_channel::<Sample>(QUEUE);
        let (states, from) = sync_channel(QUEUE);
        let worker = std::thread::spawn(move || {
            let mut started = false;
            for sample in samples {
                if let Some(state) = filtered(&mut filter, &mut started, sample)
                    && states.send(state).is_err()
                {
                    break; // the converter stopped reading this log
                }
            }
            filter.counts()
        });
        FilterThread {
            inline: None,
            to: Some(to),
            from,
            sent: 0,
            received: 0,
            pending: Vec::new(),
            worker: Some(worker),
            counts: InEkfCounts::default(),
        }
    }

    /// The same filter on the calling thread: every state is there as soon as its sample is
    /// sent (what the threaded one is checked against).
    pub fn inline(filter: OnboardInEkf) -> FilterThread {
        let (_, from) = sync_channel(0);
        FilterThread {
            inline: Some((filter, false)),
            to: None,
            from,
            sent: 0,
            received: 0,
            pending: Vec::new(),
            worker: None,
            counts: InEkfCounts::default(),
        }
    }

    pub fn imu(&mut self, t: f64, gyro: [f64; 3], accel: [f64; 3]) {
        self.send(Sample::Imu { t, gyro, accel });
    }

    /// Joint sample at `t`; its state comes back from [`states`](Self::states).
    pub fn joints(&mut self, t: f64, encoders: Encoders, orientation: [f64; 4]) {
        self.sent += 1;
        self.send(Sample::Joints { t, encoders, orientation });
    }

    fn send(&mut self, sample: Sample) {
        if let Some((filter, started)) = &mut self.inline {
            self.pending.extend(filtered(filter, started, sample));
            return;
        }
        let Some(to) = &self.to else { return };
        // A full queue: take the states waiting, so the filter is never blocked on them.
        let mut sample = sample;
        loop {
            match to.try_send(sample) {
                Ok(()) => return,
                Err(std::sync::mpsc::TrySendError::Full(s)) => {
                    sample = s;
                    self.pending.extend(self.from.try_iter());
                    if self.pending.is_empty() {
                        std::thread::yield_now();
                    }
                }
                Err(std::sync::mpsc::TrySendError::Disconnected(_)) => panic!("the filter thread ended early"),
            }
        }
    }

    /// The states that have come back, in log order; with `all`, every state of the samples
    /// sent so far (waiting for the filter to reach them).
    pub fn states(&mut self, all: bool) -> impl Iterator<Item = (f64, Vec<f64>)> + '_ {
        let mut got: Vec<(f64, Vec<f64>)> = std::mem::take(&mut self.pending);
        if self.inline.is_none() {
            got.extend(self.from.try_iter());
        }
        while all && self.received + (got.len() as u64) < self.sent {
            got.push(self.from.recv().expect("the filter thread answers every joint sample"));
        }
        self.received += got.len() as u64;
        got.into_iter()
    }

    /// Whether samples sent still owe their states.
    pub fn owes(&self) -> bool {
        self.received < self.sent
    }

    /// The next state, waiting for the filter; None when every sample sent has its state back.
    pub fn next_state(&mut self) -> Option<(f64, Vec<f64>)> {
        if !self.pending.is_empty() {
            self.received += 1;
            return Some(self.pending.remove(0));
        }
        if self.received == self.sent {
            return None;
        }
        self.received += 1;
        Some(self.from.recv().expect("the filter thread answers every joint sample"))
    }

    /// Ends the thread (every sample sent has been filtered) and keeps its counts.
    pub fn finish(&mut self) {
        if let Some((filter, _)) = &self.inline {
            self.counts = filter.counts();
        }
        self.to = None;
        if let Some(w) = self.worker.take() {
            self.counts = w.join().expect("the filter thread does not panic");
        }
    }

    /// The filter's counts (complete after `finish`).
    pub fn counts(&self) -> InEkfCounts {
        self.counts
    }
}
