//! Range checks shared by the sections: each error names `section.key`, the range with its unit and the
//! value given.

fn shown(v: f64) -> String {
    if v.is_finite() && v.abs() >= 1e9 {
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

/// `v` in (0, `max`].
pub fn positive_at_most(section: &str, key: &str, v: f64, max: f64, u: &str) -> Result<(), String> {
    if v.is_finite() && v > 0.0 && v <= max {
        Ok(())
    } else {
        Err(format!(
            "{section}.{key} must be in (0, {}]{}, got {}",
            shown(max),
            unit(u),
            shown(v)
        ))
    }
}
