//! Wake-ups: on PostgreSQL, triggers send `NOTIFY gage_queue` when a job or an evaluation
//! is queued and `NOTIFY gage_job, '<id>'` when a job's row or events change (migration
//! 0001). One listening connection per process hears them and hands them to the idle
//! workers and the event streams waiting in that process, so they react at once and poll
//! only as a fallback. On SQLite nothing notifies: a wait is a sleep, the poll as before.

use std::sync::{Arc, Weak};
use std::time::Duration;

use sqlx::postgres::PgListener;
use tokio::sync::broadcast;

use super::{Result, Store};

const QUEUE: &str = "gage_queue";
const JOB: &str = "gage_job";

/// How often a waiter woken by notifications still looks: for what nothing announces (an
/// expired lease to reap, a retry's delay running out, a notification lost while the
/// connection was down).
pub const NOTIFIED_POLL: Duration = Duration::from_secs(5);

/// Notifications a process keeps for a listener that is busy (reading the store) when
/// they arrive; a listener that falls further behind just wakes and reads.
const BACKLOG: usize = 1024;

#[derive(Clone, Debug)]
enum Note {
    Queue,
    Job(String),
}

pub(super) struct Wake {
    notes: broadcast::Sender<Note>,
}

impl Wake {
    /// Connects the listener and starts the task that fans its notifications out. The
    /// task ends with the last clone of the store.
    pub(super) async fn start(url: &str) -> Result<Arc<Wake>> {
        let mut listener = PgListener::connect(url).await?;
        listener.listen_all([QUEUE, JOB]).await?;
        let wake = Arc::new(Wake {
            notes: broadcast::channel(BACKLOG).0,
        });
        tokio::spawn(fan_out(listener, Arc::downgrade(&wake)));
        Ok(wake)
    }
}

async fn fan_out(mut listener: PgListener, wake: Weak<Wake>) {
    loop {
        // `recv` reconnects by itself when the server went away; what was sent while it
        // was gone is lost, which the waiters' fallback poll covers.
        let note = match listener.recv().await {
            Ok(n) if n.channel() == QUEUE => Note::Queue,
            Ok(n) => Note::Job(n.payload().to_string()),
            Err(e) => {
                tracing::warn!(error = %e, "database notifications lost; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        let Some(wake) = wake.upgrade() else {
            return;
        };
        // No receiver is fine: nobody in this process is waiting.
        let _ = wake.notes.send(note);
    }
}

/// What a waiter waits for: work in the queue, or news of one job. Made before the waiter
/// first reads the store, so nothing sent in between is missed.
pub struct Subscription {
    notes: Option<broadcast::Receiver<Note>>,
    job: Option<String>,
}

impl Subscription {
    /// Whether notifications wake this waiter (PostgreSQL); without them a wait is a poll.
    pub fn notified(&self) -> bool {
        self.notes.is_some()
    }

    /// Returns when what this waits for has (probably) changed. Without notifications
    /// that is a poll: after `poll`. With them, after at most `poll.max(NOTIFIED_POLL)`.
    pub async fn wait(&mut self, poll: Duration) {
        let Some(notes) = &mut self.notes else {
            tokio::time::sleep(poll).await;
            return;
        };
        let deadline = tokio::time::Instant::now() + poll.max(NOTIFIED_POLL);
        loop {
            let note = match tokio::time::timeout_at(deadline, notes.recv()).await {
                Err(_) => return,
                Ok(Ok(note)) => note,
                // Behind by more than the backlog: something changed; read.
                Ok(Err(broadcast::error::RecvError::Lagged(_))) => return,
                Ok(Err(broadcast::error::RecvError::Closed)) => {
                    tokio::time::sleep_until(deadline).await;
                    return;
                }
            };
            let wanted = match (&note, &self.job) {
                (Note::Queue, None) => true,
                (Note::Job(id), Some(job)) => id == job,
                _ => false,
            };
            if wanted {
                return;
            }
        }
    }
}

impl Store {
    /// A subscription to the queue: wakes when a job or an evaluation is queued.
    pub fn subscribe_queue(&self) -> Subscription {
        Subscription {
            notes: self.wake.as_ref().map(|w| w.notes.subscribe()),
            job: None,
        }
    }

    /// A subscription to one job: wakes when its row (status, progress) or its events
    /// change.
    pub fn subscribe_job(&self, id: &str) -> Subscription {
        Subscription {
            notes: self.wake.as_ref().map(|w| w.notes.subscribe()),
            job: Some(id.to_string()),
        }
    }
}
