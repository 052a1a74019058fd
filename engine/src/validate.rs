//! Collects field-level problems of a configuration, as (field, reason) pairs.

#[derive(Default)]
pub struct Checks {
    pub problems: Vec<(String, String)>,
}

impl Checks {
    fn bad(&mut self, field: &str, reason: &str) {
        self.problems.push((field.to_string(), reason.to_string()));
    }

    pub fn positive(&mut self, field: &str, v: f64) {
        if !(v > 0.0 && v.is_finite()) {
            self.bad(field, "must be > 0");
        }
    }

    pub fn non_negative(&mut self, field: &str, v: f64) {
        if !(v >= 0.0 && v.is_finite()) {
            self.bad(field, "must be >= 0");
        }
    }

    pub fn unit_interval(&mut self, field: &str, v: f64) {
        if !(0.0..=1.0).contains(&v) {
            self.bad(field, "must be in [0, 1]");
        }
    }

    pub fn at_least_one(&mut self, field: &str, v: usize) {
        if v == 0 {
            self.bad(field, "must be >= 1");
        }
    }

    pub fn layers(&mut self, field: &str, sizes: &[usize]) {
        if sizes.is_empty() || sizes.iter().any(|&n| n == 0 || n > 4096) {
            self.bad(field, "must list 1 or more layer sizes in 1..=4096");
        }
    }

    pub fn require(&mut self, ok: bool, field: &str, reason: &str) {
        if !ok {
            self.bad(field, reason);
        }
    }
}
