//! Bumpless transfer between two generations of a controller (a hot swap or a fail-over).
//!
//! While another generation is in control, this one *tracks* it: it takes over the weight of
//! the acceleration feedback it applies and the difference between the ν it applied and the ν
//! this one's own law gives from the same input (the offset). When it takes control the first
//! output therefore equals the old one's; then the offset decays with `tau_s` and the AF weight
//! ramps to this variant's own setting over `af_ramp_s` — the new law takes over smoothly
//! instead of in one step (ros2_control's switch plus classic bumpless transfer).

use nalgebra::Vector3;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bumpless {
    /// Weight of the AF term now applied (0 = off, 1 = on).
    pub af_weight: f64,
    /// Offset added to this law's ν.
    pub offset: Vector3<f64>,
    af_target: f64,
    af_ramp_s: f64,
    tau_s: f64,
}

/// What the generation in control reported for its last cycle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracked {
    pub af_weight: f64,
    pub offset: Vector3<f64>,
    /// The ν it applied, when it was computed from the same input sample as this cycle's.
    pub applied_same_input: Option<Vector3<f64>>,
}

impl Bumpless {
    /// A controller starting in control: AF at its own setting, no offset.
    pub fn new(af_on: bool, af_ramp_s: f64, tau_s: f64) -> Self {
        let target = if af_on { 1.0 } else { 0.0 };
        Self {
            af_weight: target,
            offset: Vector3::zeros(),
            af_target: target,
            af_ramp_s,
            tau_s,
        }
    }

    /// Not in control: follow the active generation. `raw` is this law's ν computed with the
    /// tracked AF weight (call `adopt_weight` first).
    pub fn track(&mut self, t: &Tracked, raw: &Vector3<f64>) {
        self.af_weight = t.af_weight.clamp(0.0, 1.0);
        self.offset = match t.applied_same_input {
            Some(applied) => applied - raw,
            None => t.offset,
        };
    }

    /// Take the tracked AF weight before computing `raw` for `track`.
    pub fn adopt_weight(&mut self, af_weight: f64) {
        self.af_weight = af_weight.clamp(0.0, 1.0);
    }

    /// In control, once per cycle of `dt_s`: ramp the AF weight, decay the offset.
    pub fn advance(&mut self, dt_s: f64) {
        let step = if self.af_ramp_s > 0.0 {
            dt_s / self.af_ramp_s
        } else {
            1.0
        };
        let d = self.af_target - self.af_weight;
        self.af_weight += d.clamp(-step, step);
        let decay = if self.tau_s > 0.0 {
            (-dt_s / self.tau_s).exp()
        } else {
            0.0
        };
        self.offset *= decay;
    }

    /// The ν to apply.
    pub fn apply(&self, raw: &Vector3<f64>) -> Vector3<f64> {
        raw + self.offset
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_output_after_a_takeover_equals_the_old_one() {
        let mut new = Bumpless::new(false, 1.0, 0.3);
        let old_applied = Vector3::new(0.4, -0.2, 1.0);
        new.adopt_weight(1.0);
        // The new law (other gains) gives a different ν from the same input.
        let raw = Vector3::new(0.1, 0.0, 0.5);
        new.track(
            &Tracked {
                af_weight: 1.0,
                offset: Vector3::zeros(),
                applied_same_input: Some(old_applied),
            },
            &raw,
        );
        assert!((new.apply(&raw) - old_applied).norm() < 1e-15);
    }

    #[test]
    fn offset_decays_with_tau_and_af_ramps_to_target() {
        let mut b = Bumpless::new(false, 1.0, 0.3);
        b.af_weight = 1.0;
        b.offset = Vector3::new(1.0, 0.0, 0.0);
        let dt = 0.002;
        for _ in 0..150 {
            b.advance(dt); // 0.3 s
        }
        assert!(
            (b.offset.x - (-1.0f64).exp()).abs() < 1e-9,
            "{}",
            b.offset.x
        );
        assert!((b.af_weight - 0.7).abs() < 1e-9, "{}", b.af_weight);
        for _ in 0..500 {
            b.advance(dt);
        }
        assert_eq!(b.af_weight, 0.0);
        assert!((b.offset.x - (-1.3f64 / 0.3).exp()).abs() < 1e-9);
    }

    #[test]
    fn tracking_without_a_matching_input_keeps_the_old_offset() {
        let mut b = Bumpless::new(true, 1.0, 0.3);
        let t = Tracked {
            af_weight: 0.25,
            offset: Vector3::new(0.0, 0.3, 0.0),
            applied_same_input: None,
        };
        b.adopt_weight(t.af_weight);
        b.track(&t, &Vector3::zeros());
        assert_eq!(b.offset, Vector3::new(0.0, 0.3, 0.0));
        assert_eq!(b.af_weight, 0.25);
    }

    #[test]
    fn starting_in_control_applies_the_law_unchanged() {
        let b = Bumpless::new(true, 1.0, 0.3);
        assert_eq!(b.af_weight, 1.0);
        let raw = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(b.apply(&raw), raw);
    }
}
