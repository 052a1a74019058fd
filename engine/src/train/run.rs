//! The one training loop. The CLI's run directory and the worker's database are both
//! [`Sink`]s of it, so a spec and seed give the same metrics either way.

use super::{Checkpoint, Metrics, TrainError, Trainer};

/// What the loop does after an iteration, as the sink decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Next {
    Continue,
    /// Checkpoint now and stop; the run can be resumed (shutdown, an iteration budget).
    Pause,
    /// Stop at once, storing nothing more (cancelled, or another worker owns the job).
    Stop,
}

/// Where a run's output goes.
pub trait Sink {
    type Error;
    /// Takes one iteration's metrics and says whether the run goes on.
    fn record(&mut self, m: &Metrics) -> Result<Next, Self::Error>;
    /// Stores a checkpoint; `false` when the sink no longer takes this run's output
    /// (another attempt owns the job), which stops the run.
    fn checkpoint(&mut self, ck: &Checkpoint) -> Result<bool, Self::Error>;
}

/// How a run ended.
#[derive(Debug)]
pub enum Outcome {
    /// `total_steps` reached, with the final checkpoint (already given to the sink).
    Finished(Checkpoint),
    /// Stopped early at the sink's request, with the checkpoint it can resume from.
    Paused(Checkpoint),
    /// Stopped early; nothing more was stored.
    Stopped,
}

#[derive(Debug, thiserror::Error)]
pub enum RunError<E> {
    #[error(transparent)]
    Train(TrainError),
    /// The checkpoint could not be made: resuming would lose the run.
    #[error("checkpoint: {0}")]
    Checkpoint(TrainError),
    #[error(transparent)]
    Sink(E),
}

/// Trains until `total_steps` or until the sink stops the run, checkpointing every
/// `checkpoint_every` iterations, on a pause, and at the end.
pub fn run<S: Sink>(
    trainer: &mut Trainer,
    sink: &mut S,
    checkpoint_every: u64,
) -> Result<Outcome, RunError<S::Error>> {
    let mut last: Option<Checkpoint> = None;
    while !trainer.done() {
        let m = trainer.iterate().map_err(RunError::Train)?;
        match sink.record(&m).map_err(RunError::Sink)? {
            Next::Stop => return Ok(Outcome::Stopped),
            Next::Pause => {
                return Ok(match (save(trainer, sink, &mut last)?, last) {
                    (true, Some(ck)) => Outcome::Paused(ck),
                    _ => Outcome::Stopped,
                })
            }
            Next::Continue if m.iteration % checkpoint_every.max(1) == 0 => {
                if !save(trainer, sink, &mut last)? {
                    return Ok(Outcome::Stopped);
                }
            }
            Next::Continue => {}
        }
    }
    Ok(match (save(trainer, sink, &mut last)?, last) {
        (true, Some(ck)) => Outcome::Finished(ck),
        _ => Outcome::Stopped,
    })
}

/// Checkpoints the trainer into `last`, unless `last` already holds its current
/// iteration; `false` when the sink no longer takes the run's output.
fn save<S: Sink>(
    trainer: &Trainer,
    sink: &mut S,
    last: &mut Option<Checkpoint>,
) -> Result<bool, RunError<S::Error>> {
    if last
        .as_ref()
        .is_some_and(|ck| ck.iteration() == trainer.iteration())
    {
        return Ok(true);
    }
    let ck = trainer.checkpoint().map_err(RunError::Checkpoint)?;
    let kept = sink.checkpoint(&ck).map_err(RunError::Sink)?;
    *last = Some(ck);
    Ok(kept)
}
