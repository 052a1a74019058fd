//! Per-key request rate limits: a token bucket per API key (governor's GCRA, which is the
//! bucket computed from one timestamp per key instead of a token count). Only keys that
//! authenticated get a bucket, so the table is as large as the keys in use; a key-less
//! server's requests share one. Health, readiness, metrics, the contract and the UI's
//! files need no key and are never limited.

use std::num::NonZeroU32;
use std::sync::Arc;

use axum::http::StatusCode;
use governor::clock::{Clock, DefaultClock};
use governor::{DefaultKeyedRateLimiter, Quota};
use jobs::limits::RateLimit;

use crate::Problem;

#[derive(Clone, Default)]
pub struct RateLimits(Option<Arc<(RateLimit, DefaultKeyedRateLimiter<String>)>>);

impl RateLimits {
    /// Without a limit, or with a zero rate, every request passes.
    pub fn new(limit: Option<RateLimit>) -> Self {
        Self(limit.and_then(|l| {
            let rate = NonZeroU32::new(l.requests_per_second)?;
            let burst = NonZeroU32::new(l.burst).unwrap_or(rate);
            let quota = Quota::per_second(rate).allow_burst(burst);
            Some(Arc::new((l, DefaultKeyedRateLimiter::keyed(quota))))
        }))
    }

    /// Takes one request from `key`'s bucket, or refuses it with a 429 that says when the
    /// next one will pass (whole seconds, at least 1, in `Retry-After`).
    pub fn admit(&self, key: &str) -> Result<(), Problem> {
        let Some(limiter) = &self.0 else {
            return Ok(());
        };
        let (limit, buckets) = &**limiter;
        buckets.check_key(&key.to_string()).map_err(|not_until| {
            let wait = not_until.wait_time_from(DefaultClock::default().now());
            Problem::new(
                StatusCode::TOO_MANY_REQUESTS,
                "rate-limited",
                "Too many requests",
                format!(
                    "this key may make {} requests a second, {} at once",
                    limit.requests_per_second, limit.burst
                ),
            )
            .retry_after(wait.as_secs_f64().ceil().max(1.0) as u64)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_key_gets_its_burst_then_a_429_while_another_key_passes() {
        let limits = RateLimits::new(Some(RateLimit {
            requests_per_second: 1,
            burst: 3,
        }));
        for _ in 0..3 {
            assert!(limits.admit("a").is_ok());
        }
        let refused = limits.admit("a").unwrap_err();
        assert_eq!(refused.status, StatusCode::TOO_MANY_REQUESTS);
        assert_eq!(refused.retry_after, Some(1));
        assert!(limits.admit("b").is_ok(), "buckets are per key");
        let open = RateLimits::new(None);
        assert!((0..1000).all(|_| open.admit("a").is_ok()));
    }
}
