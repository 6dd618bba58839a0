//! The parameter protocol, as ArduPilot's `GCS_Param.cpp` answers it, on simulated time:
//! PARAM_REQUEST_LIST starts a paced stream of PARAM_VALUEs on the link it came in on (sent by
//! [`ParamProtocol::poll`]), PARAM_REQUEST_READ is answered at once up to a limit per instant, and PARAM_SET
//! stores the value (clamped to the declared range) and answers with what was stored.
//!
//! A refused write (a read-only parameter, or one the simulator was not configured to offer, such as
//! SIM_LOCKSTEP without `--lockstep`) is answered as ArduPilot 4.5 answers it: STATUSTEXT "Param write denied
//! (NAME)" (with the reason where there is one) and PARAM_VALUE with the unchanged value on the link the
//! request came in on. The side effects of a change (environment, stream rates, lockstep) are the sim's: a
//! stored write comes back as a [`ParamChange`].

use crate::autopilot::param_table::{ParamError, ParamTable};
use crate::protocol::outbox::{Addressee, Outbox, Sender};
use mavedge::TrafficCounters;
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity, PARAM_VALUE_DATA};

/// PARAM_VALUEs of a PARAM_REQUEST_LIST sent per [`PARAM_SEND_PERIOD_US`] on a link:
/// ArduPilot's `queued_param_send` sends at most 5 per call on a link without flow control
/// (and at most 30 % of the link's bandwidth), so a request never becomes a burst.
pub const PARAM_SEND_MAX: usize = 5;
/// Period of the parameter stream, µs of simulated time (500 PARAM_VALUE/s at most).
pub const PARAM_SEND_PERIOD_US: u64 = 10_000;
/// PARAM_REQUEST_READs answered per link at one simulated instant: ArduPilot queues at most
/// 20 (`param_requests(20)`) and drops requests beyond.
pub const PARAM_READS_PER_INSTANT: u32 = 20;

/// A PARAM_SET that stored a value: the sim applies its side effects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamChange {
    /// Index in the parameter table.
    pub index: usize,
    pub name: &'static str,
    /// The value stored (clamped, rounded).
    pub value: f32,
    /// Who set it (SIM_LOCKSTEP = 1 makes its sender the lockstep client).
    pub from: Sender,
}

/// The parameter protocol's state per link: the PARAM_REQUEST_LIST stream and the read limit.
#[derive(Debug, Clone)]
pub struct ParamProtocol {
    /// Per link: the index of the next PARAM_VALUE of a PARAM_REQUEST_LIST, if one is being sent.
    list: Vec<Option<usize>>,
    next_send_us: u64,
    /// Per link: (simulated instant, PARAM_REQUEST_READs answered at it).
    reads: Vec<(u64, u32)>,
}

/// PARAM_VALUE of parameter `i` of `table`.
pub fn param_value(table: &ParamTable, i: usize) -> MavMessage {
    let d = table.def(i).expect("index in range");
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value: table.value(i).unwrap_or(0.0),
        param_count: table.len() as u16,
        param_index: i as u16,
        param_id: d.name.into(),
        param_type: d.kind.mav_type(),
    })
}

impl ParamProtocol {
    pub fn new(n_links: usize) -> Self {
        let n_links = n_links.max(1);
        ParamProtocol {
            list: vec![None; n_links],
            next_send_us: 0,
            reads: vec![(u64::MAX, 0); n_links],
        }
    }

    /// Whether a PARAM_REQUEST_LIST is still being answered on `link`.
    pub fn list_pending(&self, link: usize) -> bool {
        self.list.get(link).is_some_and(|s| s.is_some())
    }

    /// PARAM_REQUEST_LIST, PARAM_REQUEST_READ and PARAM_SET addressed to `us`; any other message is left
    /// alone. Returns the change a PARAM_SET stored.
    #[allow(clippy::too_many_arguments)]
    pub fn handle(
        &mut self,
        from: Sender,
        msg: &MavMessage,
        now_us: u64,
        us: Addressee,
        table: &mut ParamTable,
        out: &mut Outbox,
        counters: &mut TrafficCounters,
    ) -> Option<ParamChange> {
        match msg {
            MavMessage::PARAM_REQUEST_LIST(m) => {
                if us.check(m.target_system, m.target_component, counters) {
                    // As ArduPilot's handle_param_request_list: (re)start this link's queued
                    // stream, sent a few at a time by `poll`. A flood of requests restarts one
                    // stream; it never multiplies the replies.
                    if let Some(s) = self.list.get_mut(from.link) {
                        *s = Some(0);
                    }
                }
                None
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                if !us.check(m.target_system, m.target_component, counters) {
                    return None;
                }
                let reads = self.reads.get_mut(from.link)?;
                if reads.0 != now_us {
                    *reads = (now_us, 0);
                }
                if reads.1 >= PARAM_READS_PER_INSTANT {
                    // ArduPilot's request queue is full: the request is dropped.
                    counters.out_of_range += 1;
                    return None;
                }
                reads.1 += 1;
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < table.len())
                } else {
                    m.param_id.to_str().ok().and_then(|n| table.index_of(n))
                };
                match index {
                    Some(i) => out.reply(from.link, param_value(table, i)),
                    None => {
                        counters.out_of_range += 1;
                        tracing::debug!(index = m.param_index, id = ?m.param_id.to_str(), "unknown parameter read");
                    }
                }
                None
            }
            MavMessage::PARAM_SET(m) => {
                if !us.check(m.target_system, m.target_component, counters) {
                    return None;
                }
                let name = m.param_id.to_str().unwrap_or("");
                let Some(i) = table.index_of(name) else {
                    counters.out_of_range += 1;
                    tracing::debug!(%name, "PARAM_SET of an unknown parameter");
                    return None;
                };
                if table.out_of_range(i, m.param_value) {
                    counters.out_of_range += 1;
                }
                match table.set_by_name(name, m.param_value) {
                    Ok((_, value)) => {
                        let name = table.def(i).expect("index in range").name;
                        tracing::info!(%name, requested = m.param_value, stored = value, "parameter set");
                        // ArduPilot answers a stored PARAM_SET on every link with the stored value.
                        out.broadcast(param_value(table, i));
                        Some(ParamChange {
                            index: i,
                            name,
                            value,
                            from,
                        })
                    }
                    Err(e) => {
                        tracing::warn!(%name, error = %e, "parameter write refused");
                        let text = match &e {
                            ParamError::Locked { why, .. } => {
                                format!("Param write denied ({name}): {why}")
                            }
                            _ => format!("Param write denied ({name})"),
                        };
                        out.say(MavSeverity::MAV_SEVERITY_WARNING, text);
                        out.flush_texts();
                        // ArduPilot's `send_parameter_value(key, var_type, old_value)`: the value it
                        // kept, on the requesting link.
                        out.reply(from.link, param_value(table, i));
                        None
                    }
                }
            }
            _ => None,
        }
    }

    /// The next few PARAM_VALUEs of each link's PARAM_REQUEST_LIST, at most [`PARAM_SEND_MAX`] per
    /// [`PARAM_SEND_PERIOD_US`] of simulated time.
    pub fn poll(&mut self, now_us: u64, table: &ParamTable, out: &mut Outbox) {
        if now_us < self.next_send_us {
            return;
        }
        self.next_send_us = now_us + PARAM_SEND_PERIOD_US;
        for (link, slot) in self.list.iter_mut().enumerate() {
            let Some(mut next) = *slot else {
                continue;
            };
            for _ in 0..PARAM_SEND_MAX {
                if next >= table.len() {
                    break;
                }
                out.reply(link, param_value(table, next));
                next += 1;
            }
            *slot = (next < table.len()).then_some(next);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::param_table::P;
    use mavlink::dialects::ardupilotmega::{
        MavParamType, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    };

    const US: Addressee = Addressee {
        system_id: 1,
        component_id: 1,
    };

    fn gcs(link: usize) -> Sender {
        Sender {
            link,
            system_id: 255,
            component_id: 190,
        }
    }

    fn set(name: &str, value: f32) -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    struct Fixture {
        p: ParamProtocol,
        table: ParamTable,
        out: Outbox,
        counters: TrafficCounters,
    }

    impl Fixture {
        fn new(n_links: usize) -> Self {
            Fixture {
                p: ParamProtocol::new(n_links),
                table: ParamTable::new(n_links),
                out: Outbox::default(),
                counters: TrafficCounters::default(),
            }
        }

        fn handle(&mut self, from: Sender, msg: &MavMessage, now_us: u64) -> Option<ParamChange> {
            self.p.handle(
                from,
                msg,
                now_us,
                US,
                &mut self.table,
                &mut self.out,
                &mut self.counters,
            )
        }

        /// (link, name, value) of every PARAM_VALUE queued, and the STATUSTEXTs.
        fn sent(&mut self) -> (Vec<(Option<usize>, String, f32)>, Vec<String>) {
            let (mut values, mut texts) = (Vec::new(), Vec::new());
            for o in self.out.drain() {
                match o.msg {
                    MavMessage::PARAM_VALUE(v) => values.push((
                        o.link,
                        v.param_id.to_str().unwrap().to_string(),
                        v.param_value,
                    )),
                    MavMessage::STATUSTEXT(t) => texts.push(t.text.to_str().unwrap().to_string()),
                    m => panic!("{m:?}"),
                }
            }
            (values, texts)
        }
    }

    #[test]
    fn the_list_is_paced_per_link_and_restarted_by_a_new_request() {
        let mut f = Fixture::new(2);
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        f.handle(gcs(1), &list, 0);
        assert!(f.p.list_pending(1) && !f.p.list_pending(0));
        assert_eq!(f.out.sizes(), (0, 0), "queued, not sent at once");
        let n = f.table.len();
        let mut got = Vec::new();
        let mut now = 0;
        while f.p.list_pending(1) {
            // Polled every 2.5 ms: values only every 10 ms, at most five.
            f.p.poll(now, &f.table, &mut f.out);
            let (v, _) = f.sent();
            assert!(v.len() <= PARAM_SEND_MAX);
            assert!(v.iter().all(|(l, _, _)| *l == Some(1)));
            if !v.is_empty() {
                assert_eq!(now % PARAM_SEND_PERIOD_US, 0, "{now}");
            }
            got.extend(v.into_iter().map(|(_, n, _)| n));
            now += 2_500;
            // Halfway, the GCS asks again: the stream starts over, it does not double.
            if got.len() == 10 && now == 20_000 {
                f.handle(gcs(1), &list, now);
            }
        }
        assert_eq!(got.len(), n + 10);
        let names: Vec<_> = (0..n).map(|i| f.table.def(i).unwrap().name).collect();
        assert_eq!(got[10..], names[..]);
    }

    #[test]
    fn reads_by_name_and_index_up_to_the_limit_per_instant() {
        let mut f = Fixture::new(1);
        let read = |index: i16, name: &str| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: index,
                target_system: 1,
                target_component: 1,
                param_id: name.into(),
            })
        };
        f.handle(gcs(0), &read(-1, "FS_GCS_TIMEOUT"), 0);
        f.handle(gcs(0), &read(P::SysidMygcs as i16, ""), 0);
        f.handle(gcs(0), &read(-1, "NO_SUCH_PARAM"), 0);
        f.handle(gcs(0), &read(i16::MAX, ""), 0);
        let (v, _) = f.sent();
        assert_eq!(
            v,
            [
                (Some(0), "FS_GCS_TIMEOUT".into(), 5.0),
                (Some(0), "SYSID_MYGCS".into(), 255.0)
            ]
        );
        assert_eq!(f.counters.out_of_range, 2);
        for _ in 0..PARAM_READS_PER_INSTANT {
            f.handle(gcs(0), &read(0, ""), 1);
        }
        f.handle(gcs(0), &read(0, ""), 1);
        assert_eq!(f.sent().0.len(), PARAM_READS_PER_INSTANT as usize);
        f.handle(gcs(0), &read(0, ""), 2);
        assert_eq!(f.sent().0.len(), 1, "a new instant, a new allowance");
    }

    #[test]
    fn a_stored_set_is_broadcast_and_a_refused_one_answered_on_its_link() {
        let mut f = Fixture::new(2);
        let change = f.handle(gcs(1), &set("FS_PILOT_TIMEOUT", 9.0), 0).unwrap();
        assert_eq!(
            (change.name, change.value, change.from),
            ("FS_PILOT_TIMEOUT", 3.0, gcs(1))
        );
        assert_eq!(
            f.sent().0,
            [(None, "FS_PILOT_TIMEOUT".into(), 3.0)],
            "clamped"
        );
        assert_eq!(f.counters.out_of_range, 1);
        // Read only: ArduPilot's text, the unchanged value, on the requesting link.
        assert_eq!(f.handle(gcs(1), &set("SIM_SPEEDUP", 5.0), 0), None);
        assert_eq!(
            f.sent(),
            (
                vec![(Some(1), "SIM_SPEEDUP".into(), 1.0)],
                vec!["Param write denied (SIM_SPEEDUP)".into()]
            )
        );
        // Locked by the simulator's configuration: the text says why.
        f.table.lock(P::SimLockstep, "no --lockstep");
        assert_eq!(f.handle(gcs(0), &set("SIM_LOCKSTEP", 1.0), 0), None);
        let (v, t) = f.sent();
        assert_eq!(v, [(Some(0), "SIM_LOCKSTEP".into(), 0.0)]);
        assert_eq!(t, ["Param write denied (SIM_LOCKSTEP): no --lockstep"]);
        assert!(t[0].len() <= 50, "fits a STATUSTEXT");
        // Unknown names and other vehicles' parameters: no answer.
        assert_eq!(f.handle(gcs(0), &set("NO_SUCH_PARAM", 1.0), 0), None);
        let mut other = set("FS_PILOT_TIMEOUT", 1.0);
        if let MavMessage::PARAM_SET(m) = &mut other {
            m.target_system = 7;
        }
        assert_eq!(f.handle(gcs(0), &other, 0), None);
        assert_eq!(f.sent(), (vec![], vec![]));
        assert_eq!(f.counters.wrong_target, 1);
        assert_eq!(f.table.get(P::FsPilotTimeout), 3.0);
    }
}
