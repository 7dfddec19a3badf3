//! Session metrics for surgical training: how hard, how long, how deep.

/// What a session did, accumulated tick by tick from the rendered force.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionMetrics {
    /// The force above which time is counted as unsafe (N).
    pub safe_force_n: f64,
    /// Ticks recorded.
    pub ticks: u64,
    /// Simulated time recorded (s).
    pub time_s: f64,
    /// Largest rendered force length (N).
    pub peak_force_n: f64,
    /// Largest raw (model) force length (N), before the pipeline.
    pub peak_raw_force_n: f64,
    /// Time with the rendered force above `safe_force_n` (s).
    pub time_above_safe_s: f64,
    /// Time with the tool in contact (s).
    pub contact_time_s: f64,
    /// Number of contact episodes (contact starting after no contact).
    pub contacts_started: u64,
    /// Largest indentation: the largest displacement of a held cell (m).
    pub max_indentation_m: f64,
    /// Ticks that reported a fault.
    pub fault_ticks: u64,
    /// Engagements refused because the contact set was full.
    pub contact_overflow: u64,
    in_contact: bool,
}

impl SessionMetrics {
    /// Empty metrics with the given safe-force threshold (N).
    pub fn new(safe_force_n: f64) -> Self {
        Self {
            safe_force_n,
            ticks: 0,
            time_s: 0.0,
            peak_force_n: 0.0,
            peak_raw_force_n: 0.0,
            time_above_safe_s: 0.0,
            contact_time_s: 0.0,
            contacts_started: 0,
            max_indentation_m: 0.0,
            fault_ticks: 0,
            contact_overflow: 0,
            in_contact: false,
        }
    }

    /// Adds one tick of `dt_s` seconds.
    pub fn record(
        &mut self,
        force_n: [f64; 3],
        raw_force_n: [f64; 3],
        contact: bool,
        indentation_m: f64,
        fault: bool,
        dt_s: f64,
    ) {
        let dt = if dt_s.is_finite() && dt_s > 0.0 {
            dt_s
        } else {
            0.0
        };
        self.ticks += 1;
        self.time_s += dt;
        let f = len(force_n);
        if f.is_finite() {
            self.peak_force_n = self.peak_force_n.max(f);
            if f > self.safe_force_n {
                self.time_above_safe_s += dt;
            }
        }
        let r = len(raw_force_n);
        if r.is_finite() {
            self.peak_raw_force_n = self.peak_raw_force_n.max(r);
        }
        if contact {
            self.contact_time_s += dt;
            if !self.in_contact {
                self.contacts_started += 1;
            }
            if indentation_m.is_finite() {
                self.max_indentation_m = self.max_indentation_m.max(indentation_m);
            }
        }
        self.in_contact = contact;
        if fault {
            self.fault_ticks += 1;
        }
    }
}

#[inline]
fn len(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulates() {
        let mut m = SessionMetrics::new(2.0);
        let dt = 1e-3;
        m.record([0.0; 3], [0.0; 3], false, 0.0, false, dt);
        m.record([0.0, 0.0, 1.0], [0.0, 0.0, 1.5], true, 0.004, false, dt);
        m.record([0.0, 3.0, 0.0], [0.0, 9.0, 0.0], true, 0.006, false, dt);
        m.record([0.0; 3], [f64::NAN; 3], false, f64::NAN, true, dt);
        m.record([0.0, 0.0, 0.5], [0.0; 3], true, 0.001, false, dt);
        assert_eq!(m.ticks, 5);
        assert_eq!(m.peak_force_n, 3.0);
        assert_eq!(m.peak_raw_force_n, 9.0);
        assert!((m.time_above_safe_s - 1e-3).abs() < 1e-15);
        assert!((m.contact_time_s - 3e-3).abs() < 1e-15);
        assert_eq!(m.contacts_started, 2);
        assert_eq!(m.max_indentation_m, 0.006);
        assert_eq!(m.fault_ticks, 1);
    }
}
