//! Progress reporting shared by the long-running library calls (collect, convert): the library
//! calls a `Reporter`, and only the command draws bars from it.

/// Progress callbacks; the command draws them (indicatif), the library never prints.
pub trait Reporter: Sync {
    fn start(&self, _episodes_to_run: usize) {}
    fn episode_done(&self, _episode_id: u64, _steps: usize) {}
}

pub struct NoReport;
impl Reporter for NoReport {}
