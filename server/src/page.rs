//! Pages of a list (jobs, sweeps, evaluations, models): `after` (an opaque cursor) and
//! `limit`, and the page's JSON shape.

use serde::Deserialize;

use crate::{bad_query, Problem};

/// Cursors are opaque to clients: `c` + the last item's sequence number in hex, at most
/// 15 digits (the schema's pattern `^c[0-9a-f]{1,15}$`).
pub(crate) fn decode_cursor(c: &str) -> Option<i64> {
    c.strip_prefix('c')
        .filter(|h| {
            (1..=15).contains(&h.len())
                && h.bytes()
                    .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase())
        })
        .and_then(|h| i64::from_str_radix(h, 16).ok())
}

/// The query of a list without filters.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct PageQuery {
    pub(crate) after: Option<String>,
    pub(crate) limit: Option<i64>,
}

/// A page asked for by `after` (a cursor) and `limit` (1..=100, 20 by default).
pub(crate) struct PageRequest {
    /// The `seq` the page starts below.
    pub(crate) before: Option<i64>,
    pub(crate) limit: i64,
}

/// A query's `limit`: `default` when absent, else within `1..=max`, or a 422 naming it.
pub(crate) fn limit(asked: Option<i64>, default: i64, max: i64) -> Result<i64, Problem> {
    let limit = asked.unwrap_or(default);
    if !(1..=max).contains(&limit) {
        return Err(bad_query("limit", &format!("must be in 1..={max}")));
    }
    Ok(limit)
}

impl PageRequest {
    pub(crate) fn new(after: Option<&str>, limit: Option<i64>) -> Result<Self, Problem> {
        let limit = self::limit(limit, 20, 100)?;
        let before = match after {
            Some(c) => Some(
                decode_cursor(c)
                    .ok_or_else(|| bad_query("after", "not a cursor this server issued"))?,
            ),
            None => None,
        };
        Ok(Self { before, limit })
    }

    /// Items fetched with `limit + 1` as the page, listed under `name`, with whether more
    /// follow and the cursor of the next page.
    pub(crate) fn page<T>(
        &self,
        name: &'static str,
        mut items: Vec<T>,
        seq: impl Fn(&T) -> i64,
    ) -> Page<T> {
        let has_more = items.len() as i64 > self.limit;
        items.truncate(self.limit as usize);
        let next_cursor = if has_more {
            items.last().map(|i| format!("c{:x}", seq(i)))
        } else {
            None
        };
        Page {
            name,
            items,
            has_more,
            next_cursor,
        }
    }
}

/// One page of a list (`GET /v1/jobs`, `/v1/sweeps`, `/v1/evaluations`, `/v1/models`):
/// `{<name>: [...], "has_more": ..., "next_cursor": ...}`.
pub(crate) struct Page<T> {
    name: &'static str,
    pub(crate) items: Vec<T>,
    has_more: bool,
    next_cursor: Option<String>,
}

impl<T> Page<T> {
    /// The same page with `items` in place of its own (each made from one of them).
    pub(crate) fn with_items<U>(self, items: Vec<U>) -> Page<U> {
        Page {
            name: self.name,
            items,
            has_more: self.has_more,
            next_cursor: self.next_cursor,
        }
    }
}

impl<T: serde::Serialize> serde::Serialize for Page<T> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = s.serialize_map(Some(3))?;
        map.serialize_entry(self.name, &self.items)?;
        map.serialize_entry("has_more", &self.has_more)?;
        map.serialize_entry("next_cursor", &self.next_cursor)?;
        map.end()
    }
}
