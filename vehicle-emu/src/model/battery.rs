//! The battery behind the thrusters (`[battery]` of the vehicle file, optional): an
//! open-circuit voltage and an internal resistance, so that the thrusters' current sags the
//! voltage the ESCs see, and the T200's thrust scales with that voltage.
//!
//! Without a `[battery]` section the thrusters run at the voltage their table is given for
//! (`[t200]`, 16 V) and nothing here acts: today's behaviour.
//!
//! # Model and sources
//! - **Thrust against voltage**: Blue Robotics' T200 performance data (10–20 V, see
//!   `../shared/reference/ardusub-mavlink.md` D4) gives full forward thrust 5.25 kgf at 16 V,
//!   4.52 kgf at 14 V and ≈ 3.7 kgf at 12 V. A power law `(V / 16 V)^k` through them gives
//!   k = 1.12 (14 V) and 1.22 (12 V); `thrust_voltage_exponent` 1.2. (The reference note's
//!   suggestion of k = 2 is unverified and does not fit those figures.) The shape of the curve
//!   (dead band, linear fraction) is taken as independent of voltage.
//! - **Current against thrust**: momentum theory makes the electrical power grow as
//!   |thrust|^1.5, so one thruster draws `I = I_full · (V_ref / V) · (|F| / F_max)^1.5`, with
//!   `I_full` its current at full thrust at the table's voltage: 24 A at 16 V (Blue Robotics'
//!   product-page figure, **unconfirmed** from a primary source). Reverse thrust is charged
//!   against the forward maximum (an **assumption**).
//! - **Terminal voltage**: `V = V_oc − R · (I_hotel + Σ I_i(V))`. Since each `I_i` goes as
//!   1/V this is a quadratic in V, solved exactly (the larger root). When the battery cannot
//!   deliver the power asked (no real root) the voltage collapses to its maximum-power point
//!   `(V_oc − R·I_hotel) / 2`, as a real pack's would before its protection cuts it.
//! - **Open-circuit voltage and resistance**: Blue Robotics' BlueROV2 battery is a 4S Li-ion
//!   pack (14.8 V nominal, 16.8 V full). The internal resistance 0.03 Ω is an **assumption**
//!   (4S of 18650-class cells in parallel strings, about 30–50 mΩ each, plus wiring).
//!   Discharge over a mission is not modelled: a campaign draws the open-circuit voltage over
//!   the pack's range instead.
//!
//! Everything here is a pure function of its arguments.

use serde::{Deserialize, Serialize};

/// `[battery]`: the pack that feeds the thrusters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BatteryParams {
    /// Open-circuit (unloaded) voltage, V. 16.0: the table's voltage, so that an unloaded
    /// battery gives the table's thrust. A 4S Li-ion pack: 16.8 full, 14.8 nominal.
    pub open_circuit_voltage_v: f64,
    /// Internal resistance of the pack and its wiring, Ω, ≥ 0. 0.03: **assumed**.
    pub internal_resistance_ohm: f64,
    /// The voltage the `[t200]` table (and any per-thruster override) is given for, V. 16:
    /// Blue Robotics' 16 V figures (5.25 / 4.1 kgf).
    pub reference_voltage_v: f64,
    /// k in thrust ∝ (V / reference)^k. 1.2, fitted to Blue Robotics' 12, 14 and 16 V
    /// full-thrust figures (see the module doc).
    pub thrust_voltage_exponent: f64,
    /// Current of one thruster at full forward thrust at the reference voltage, A. 24:
    /// Blue Robotics' product page for the T200 at 16 V (**unconfirmed**).
    pub full_thrust_current_a: f64,
    /// Current of everything else (Navigator, Raspberry Pi, camera, lights), A, ≥ 0. 1.0:
    /// **assumed** (about 15 W).
    pub hotel_current_a: f64,
}

impl Default for BatteryParams {
    fn default() -> Self {
        Self {
            open_circuit_voltage_v: 16.0,
            internal_resistance_ohm: 0.03,
            reference_voltage_v: 16.0,
            thrust_voltage_exponent: 1.2,
            full_thrust_current_a: 24.0,
            hotel_current_a: 1.0,
        }
    }
}

impl BatteryParams {
    /// Checks physical sense; returns the offending key (`battery.…`) and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let check = |key: &str, v: f64, ok: bool, what: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err((format!("battery.{key}"), format!("must be {what}, got {v}")))
            }
        };
        let v = self.open_circuit_voltage_v;
        check(
            "open_circuit_voltage_v",
            v,
            v > 0.0 && v <= 60.0,
            "in (0, 60] V",
        )?;
        let r = self.internal_resistance_ohm;
        check(
            "internal_resistance_ohm",
            r,
            (0.0..=1.0).contains(&r),
            "in [0, 1] Ω",
        )?;
        let v = self.reference_voltage_v;
        check(
            "reference_voltage_v",
            v,
            v > 0.0 && v <= 60.0,
            "in (0, 60] V",
        )?;
        let k = self.thrust_voltage_exponent;
        check(
            "thrust_voltage_exponent",
            k,
            (0.0..=3.0).contains(&k),
            "in [0, 3]",
        )?;
        let i = self.full_thrust_current_a;
        check("full_thrust_current_a", i, i >= 0.0, "≥ 0 A")?;
        let i = self.hotel_current_a;
        check("hotel_current_a", i, i >= 0.0, "≥ 0 A")
    }

    /// The thrusters' share of the power, W: Σ I_full · V_ref · (|F_i| / F_max)^1.5, so that
    /// their current at a voltage V is this / V.
    pub fn thruster_power_w(&self, thrust_n: &[f64], max_thrust_n: f64) -> f64 {
        if max_thrust_n <= 0.0 {
            return 0.0;
        }
        let per_unit = self.full_thrust_current_a * self.reference_voltage_v;
        thrust_n
            .iter()
            .map(|f| per_unit * (f.abs() / max_thrust_n).min(10.0).powf(1.5))
            .sum()
    }

    /// Terminal voltage, V, with the thrusters delivering `thrust_n` (their table's full
    /// forward thrust `max_thrust_n` at the reference voltage): the larger root of
    /// V² − (V_oc − R·I_hotel)·V + R·P = 0, or the maximum-power point when there is none.
    pub fn terminal_voltage_v(&self, thrust_n: &[f64], max_thrust_n: f64) -> f64 {
        let a = self.open_circuit_voltage_v - self.internal_resistance_ohm * self.hotel_current_a;
        let p = self.thruster_power_w(thrust_n, max_thrust_n);
        let disc = a * a - 4.0 * self.internal_resistance_ohm * p;
        if disc >= 0.0 {
            0.5 * (a + disc.sqrt())
        } else {
            0.5 * a.max(0.0)
        }
    }

    /// Total current at that voltage, A.
    pub fn current_a(&self, thrust_n: &[f64], max_thrust_n: f64) -> f64 {
        let v = self.terminal_voltage_v(thrust_n, max_thrust_n);
        self.hotel_current_a + self.thruster_power_w(thrust_n, max_thrust_n) / v.max(1e-6)
    }

    /// Factor on the table's thrust at a terminal voltage: (V / V_ref)^k.
    pub fn thrust_scale(&self, voltage_v: f64) -> f64 {
        (voltage_v.max(0.0) / self.reference_voltage_v).powf(self.thrust_voltage_exponent)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unloaded_table_voltage_gives_the_table() {
        let b = BatteryParams {
            hotel_current_a: 0.0,
            ..Default::default()
        };
        let v = b.terminal_voltage_v(&[0.0; 6], 51.5);
        assert!((v - 16.0).abs() < 1e-12, "{v}");
        assert!((b.thrust_scale(v) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn the_power_law_passes_near_blue_robotics_figures() {
        let b = BatteryParams::default();
        // 14 V: 4.52 / 5.25 kgf; 12 V: 3.7 / 5.25 kgf, within 3 %.
        for (v, ratio) in [(14.0, 4.52 / 5.25), (12.0, 3.7 / 5.25)] {
            let s = b.thrust_scale(v);
            assert!((s / ratio - 1.0).abs() < 0.03, "{v} V: {s} vs {ratio}");
        }
    }

    #[test]
    fn current_sags_the_voltage_and_the_root_satisfies_ohms_law() {
        let b = BatteryParams::default();
        let thrust = [51.5, 51.5, 51.5, 51.5, 0.0, 0.0];
        let v = b.terminal_voltage_v(&thrust, 51.5);
        assert!(v < 16.0 - 1.0, "four thrusters at full: {v} V");
        let i = b.current_a(&thrust, 51.5);
        assert!((b.open_circuit_voltage_v - b.internal_resistance_ohm * i - v).abs() < 1e-9);
        // Four at full draw about 4 × 24 A (a little more at the sagged voltage).
        assert!(i > 96.0 && i < 130.0, "{i} A");
        // More thrust, lower voltage.
        let v_half = b.terminal_voltage_v(&thrust.map(|f| 0.5 * f), 51.5);
        assert!(v_half > v && v_half < 16.0);
    }

    #[test]
    fn an_impossible_load_collapses_to_the_maximum_power_point() {
        let b = BatteryParams {
            internal_resistance_ohm: 0.5,
            ..Default::default()
        };
        let v = b.terminal_voltage_v(&[51.5; 6], 51.5);
        assert!((v - 0.5 * (16.0 - 0.5 * 1.0)).abs() < 1e-12, "{v}");
    }

    #[test]
    fn bad_values_are_named() {
        let b = BatteryParams {
            internal_resistance_ohm: -0.1,
            ..Default::default()
        };
        assert_eq!(
            b.validate().unwrap_err().0,
            "battery.internal_resistance_ohm"
        );
        let b = BatteryParams {
            open_circuit_voltage_v: f64::NAN,
            ..Default::default()
        };
        assert_eq!(
            b.validate().unwrap_err().0,
            "battery.open_circuit_voltage_v"
        );
        assert!(BatteryParams::default().validate().is_ok());
    }
}
