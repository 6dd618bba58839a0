//! Values typed on the command line, parsed in one place for every binary of the edge (companion,
//! vehicle-emu, subsweep-relay). Each parser fits clap's `value_parser` (a `fn(&str) -> Result<T, String>` or
//! a closure made by [`number_in`] / [`positive_up_to`]), so a bad value is refused before anything starts,
//! by clap, naming the flag (`invalid value '-1' for '--rate <RATE>'`) and then what was expected, with its
//! range and unit. Numbers are finite: `nan` and `inf` are refused everywhere.
//!
//! ```
//! use mavedge::cli::values;
//! assert_eq!(values::speedup("max"), Ok(f64::INFINITY));
//! assert_eq!(values::numbers("0.1, -0.2", ["north", "east"]), Ok([0.1, -0.2]));
//! assert!(values::positive_up_to(400.0, "Hz")("0").unwrap_err().contains("(0, 400] Hz"));
//! ```

/// Above this a paced speed-up means nothing (the simulation cannot run that fast): say "max".
pub const MAX_SPEEDUP: f64 = 1e6;

/// A number as written, or an error that quotes it.
fn finite(s: &str, what: &str) -> Result<f64, String> {
    let t = s.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(format!("{what} '{t}' must be a finite number")),
        Err(_) => Err(format!("{what} '{t}' is not a number")),
    }
}

/// Shows a bound as typed: `1e6` rather than `1000000`.
fn shown(v: f64) -> String {
    if v.abs() >= 1e5 {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn unit(u: &str) -> String {
    if u.is_empty() {
        String::new()
    } else {
        format!(" {u}")
    }
}

/// A number in [`lo`, `hi`] (with its unit for the error), as a clap value parser.
pub fn number_in(
    lo: f64,
    hi: f64,
    u: &'static str,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s| {
        let v = finite(s, "value")?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!(
                "'{}' must be within [{}, {}]{}",
                s.trim(),
                shown(lo),
                shown(hi),
                unit(u)
            ))
        }
    }
}

/// A number in (0, `hi`] (a duration, a rate, a timeout), as a clap value parser.
pub fn positive_up_to(
    hi: f64,
    u: &'static str,
) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync + 'static {
    move |s| {
        let v = finite(s, "value")?;
        if v > 0.0 && v <= hi {
            Ok(v)
        } else {
            Err(format!(
                "'{}' must be within (0, {}]{}",
                s.trim(),
                shown(hi),
                unit(u)
            ))
        }
    }
}

/// A probability, [0, 1].
pub fn probability(s: &str) -> Result<f64, String> {
    let v = finite(s, "probability")?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("probability '{}' must be within [0, 1]", s.trim()))
    }
}

/// A speed-up, simulated seconds per wall second: a number in (0, [`MAX_SPEEDUP`]], or `max` (or 0) for
/// as fast as possible, which is `f64::INFINITY`.
pub fn speedup(s: &str) -> Result<f64, String> {
    let t = s.trim();
    if t.eq_ignore_ascii_case("max") {
        return Ok(f64::INFINITY);
    }
    let v = finite(t, "speed-up")?;
    if v == 0.0 {
        return Ok(f64::INFINITY);
    }
    if v < 0.0 {
        return Err(format!(
            "speed-up '{t}' must be >= 0 (0 or \"max\": as fast as possible)"
        ));
    }
    if v > MAX_SPEEDUP {
        return Err(format!(
            "speed-up '{t}' is above {MAX_SPEEDUP:e}; use \"max\" (or 0) for as fast as possible"
        ));
    }
    Ok(v)
}

/// A paced speed-up: a number in (0, [`MAX_SPEEDUP`]]; there is no "as fast as possible" here.
pub fn paced_speedup(s: &str) -> Result<f64, String> {
    let t = s.trim();
    match finite(t, "speed-up") {
        Ok(v) if v > 0.0 && v <= MAX_SPEEDUP => Ok(v),
        Ok(_) => Err(format!(
            "speed-up '{t}' must be a number in (0, {MAX_SPEEDUP:e}] (leave --speedup out for lockstep as \
             fast as the machine allows)"
        )),
        Err(e) => Err(e),
    }
}

/// `N` comma-separated finite numbers, named `names` in the errors (e.g. `["north", "east"]`).
pub fn numbers<const N: usize>(s: &str, names: [&str; N]) -> Result<[f64; N], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != N {
        return Err(format!(
            "'{s}': expected {} (comma-separated numbers)",
            names.map(|n| n.to_uppercase()).join(",")
        ));
    }
    let mut out = [0.0; N];
    for (i, (p, name)) in parts.iter().zip(names).enumerate() {
        out[i] = finite(p, name).map_err(|e| format!("'{s}': {e}"))?;
    }
    Ok(out)
}

/// A pair `[surge, sway]` of body-frame values (e.g. `--tau-max 0.1,0.1`).
pub fn surge_sway(s: &str) -> Result<[f64; 2], String> {
    numbers(s, ["surge", "sway"])
}

/// A horizontal vector `[north, east]` in the local NED frame (e.g. `--current 0.1,0` in m/s).
pub fn north_east(s: &str) -> Result<[f64; 2], String> {
    numbers(s, ["north", "east"])
}

/// A water current `N,E` or `N,E,D` in m/s (down 0 when left out).
pub fn current_ned(s: &str) -> Result<[f64; 3], String> {
    match s.split(',').count() {
        2 => north_east(s).map(|[n, e]| [n, e, 0.0]),
        3 => numbers(s, ["north", "east", "down"]),
        _ => Err(format!("current '{s}': expected N,E or N,E,D in m/s")),
    }
}

/// A geographic position `LAT,LON` in degrees (WGS84).
pub fn lat_lon(s: &str) -> Result<(f64, f64), String> {
    let [lat, lon] = numbers(s, ["lat", "lon"])?;
    if lat.abs() <= 90.0 && lon.abs() <= 180.0 {
        Ok((lat, lon))
    } else {
        Err(format!(
            "'{s}': latitude must be within ±90 and longitude within ±180 degrees"
        ))
    }
}

/// `NAME=VALUE` with a number value (a parameter set at boot, e.g. `FS_PILOT_TIMEOUT=1.5`).
pub fn name_value(s: &str) -> Result<(String, f32), String> {
    let (name, value) = s
        .split_once('=')
        .ok_or_else(|| format!("'{s}': expected NAME=VALUE"))?;
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("'{s}': the name before '=' is empty"));
    }
    let v = finite(value, name)?;
    Ok((name.to_string(), v as f32))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speedups() {
        assert_eq!(speedup("max"), Ok(f64::INFINITY));
        assert_eq!(speedup("MAX"), Ok(f64::INFINITY));
        assert_eq!(speedup("0"), Ok(f64::INFINITY));
        assert_eq!(speedup("20"), Ok(20.0));
        for bad in ["-1", "nan", "inf", "1e300", "fast"] {
            let e = speedup(bad).unwrap_err();
            assert!(e.contains("speed-up") && e.contains(bad), "{bad}: {e}");
        }
        assert_eq!(paced_speedup("1"), Ok(1.0));
        for bad in ["0", "max", "-2", "1e7", "nan"] {
            assert!(
                paced_speedup(bad).unwrap_err().contains("speed-up"),
                "{bad}"
            );
        }
    }

    #[test]
    fn ranges_say_range_and_unit() {
        let rate = positive_up_to(400.0, "Hz");
        assert_eq!(rate("20"), Ok(20.0));
        assert_eq!(rate("400"), Ok(400.0));
        for bad in ["0", "-1", "400.5", "inf", "nan", "x"] {
            let e = rate(bad).unwrap_err();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        assert!(rate("0").unwrap_err().contains("(0, 400] Hz"));
        let depth = number_in(0.0, 300.0, "m");
        assert_eq!(depth("0"), Ok(0.0));
        assert!(depth("-0.5").unwrap_err().contains("[0, 300] m"));
        assert!(positive_up_to(1e9, "s")("2e9").unwrap_err().contains("1e9"));
        assert_eq!(probability("0.2"), Ok(0.2));
        assert!(probability("1.5").unwrap_err().contains("[0, 1]"));
        assert!(probability("nan").unwrap_err().contains("finite"));
    }

    #[test]
    fn vectors_name_the_component_that_is_wrong() {
        assert_eq!(north_east(" 0.1 , -0.2 "), Ok([0.1, -0.2]));
        assert_eq!(surge_sway("0.3,0.5"), Ok([0.3, 0.5]));
        assert!(north_east("nan,0").unwrap_err().contains("north"));
        assert!(north_east("0,x").unwrap_err().contains("east"));
        assert!(north_east("1").unwrap_err().contains("NORTH,EAST"));
        assert_eq!(current_ned("0.2,-0.1"), Ok([0.2, -0.1, 0.0]));
        assert_eq!(current_ned("0.2,-0.1,0.05"), Ok([0.2, -0.1, 0.05]));
        assert!(current_ned("1,2,3,4").unwrap_err().contains("N,E or N,E,D"));
        assert!(current_ned("1,2,inf").unwrap_err().contains("down"));
        assert_eq!(lat_lon("-35.36,149.16"), Ok((-35.36, 149.16)));
        assert!(lat_lon("95,0").unwrap_err().contains("±90"));
        assert_eq!(
            name_value("FS_PILOT_TIMEOUT=1.5"),
            Ok(("FS_PILOT_TIMEOUT".into(), 1.5))
        );
        assert!(name_value("X").unwrap_err().contains("NAME=VALUE"));
        assert!(name_value("X=y").unwrap_err().contains("not a number"));
        assert!(name_value("=1").unwrap_err().contains("empty"));
    }
}
