//! The verdict: the sentence a mission ends on (the binary's last line, the live page's
//! banner, a finished run's page), from what report.json records, so that a run opened
//! again later (`companion report RUN_DIR --serve`) says what its flight said.

use crate::mission::outcome::Ending;

/// What the verdict is decided on: report.json's fields of the same names.
#[derive(Debug, Clone, PartialEq)]
pub struct VerdictFacts<'a> {
    pub ending: &'a Ending,
    pub funnel_violations: u64,
    pub control_steps: u64,
    pub max_error_ratio: f64,
    /// Contacts of the hull with the world.
    pub contacts: usize,
    pub replans: usize,
    pub coverage_reachable: f64,
    /// Replanning was on for the flight (then the replan figures are said even if none).
    pub replanning: bool,
}

/// The verdict, and whether a contact failed a survey that otherwise was not aborted
/// (exit 2 then, whatever the ending).
pub fn verdict(f: &VerdictFacts) -> (String, bool) {
    let mut v = match f.ending {
        Ending::Completed if f.funnel_violations == 0 => "completed, funnel held".to_string(),
        Ending::Completed => format!(
            "completed, FUNNEL BROKEN ({} of {} steps outside rho_p, max |e|/rho {:.2})",
            f.funnel_violations, f.control_steps, f.max_error_ratio
        ),
        Ending::Interrupted => "interrupted".to_string(),
        Ending::Aborted(r) => format!("ABORTED: {r}"),
        Ending::NotStarted(why) => format!("NOT STARTED: {why}"),
    };
    // A contact is a failed survey, whatever else happened.
    let contact_failed = f.contacts > 0 && !matches!(f.ending, Ending::Aborted(_));
    if contact_failed {
        v = format!("FAILED: {} CONTACT(S) with the world; {v}", f.contacts);
    }
    if f.contacts > 0 || f.replans > 0 || f.replanning {
        v.push_str(&format!(
            "; {} replans, contacts {}, reachable coverage {:.3}",
            f.replans, f.contacts, f.coverage_reachable
        ));
    }
    (v, contact_failed)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mission::outcome::AbortReason;

    fn facts(ending: &Ending) -> VerdictFacts<'_> {
        VerdictFacts {
            ending,
            funnel_violations: 0,
            control_steps: 100,
            max_error_ratio: 0.4,
            contacts: 0,
            replans: 0,
            coverage_reachable: 1.0,
            replanning: false,
        }
    }

    #[test]
    fn each_ending_says_how_it_ended() {
        let done = Ending::Completed;
        assert_eq!(
            verdict(&facts(&done)),
            ("completed, funnel held".into(), false)
        );
        let broken = VerdictFacts {
            funnel_violations: 3,
            max_error_ratio: 1.2,
            ..facts(&done)
        };
        let (v, _) = verdict(&broken);
        assert!(v.starts_with("completed, FUNNEL BROKEN (3 of 100"), "{v}");
        let aborted = Ending::Aborted(AbortReason::LinkLost { after_s: 5.0 });
        assert!(verdict(&facts(&aborted)).0.starts_with("ABORTED: "));
        let hit = VerdictFacts {
            contacts: 2,
            ..facts(&done)
        };
        let (v, failed) = verdict(&hit);
        assert!(failed);
        assert!(
            v.starts_with("FAILED: 2 CONTACT(S)") && v.contains("contacts 2"),
            "{v}"
        );
    }
}
