//! Counts of traffic in and out, bad traffic by kind.

/// Never reset; logged at shutdown and reported in run summaries. Every datagram or frame
/// that is dropped lands in exactly one of the "bad" fields, so [`TrafficCounters::bad_total`]
/// says how much was refused.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TrafficCounters {
    pub datagrams_in: u64,
    pub messages_in: u64,
    pub messages_out: u64,
    /// Datagrams from which no frame could be read (bad CRC, random bytes, truncated).
    pub garbage_datagrams: u64,
    /// Frames with a message id outside the ardupilotmega dialect.
    pub unknown_msgid: u64,
    /// Frames with a valid CRC whose payload could not be decoded (e.g. a bad enum value),
    /// or with an incompatibility flag MAVLink 2 does not define.
    pub parse_errors: u64,
    /// Messages for another system or component.
    pub wrong_target: u64,
    /// Pilot input from a system other than SYSID_MYGCS.
    pub wrong_sender: u64,
    /// Values outside their documented range (clamped or ignored).
    pub out_of_range: u64,
    /// Datagrams that could not be sent (socket full, no route).
    pub send_errors: u64,
    /// Unsigned frames (MAVLink 1 included) refused because signing is required.
    pub unsigned_rejected: u64,
    /// Signed frames whose signature does not match the key.
    pub bad_signature: u64,
    /// Validly signed frames with a timestamp not newer than their stream's last, or a new
    /// stream more than a minute behind our clock (the MAVLink spec's replay rules).
    pub replayed: u64,
    /// Datagrams from a sender other than the locked peer (udpin) or the destination (udpout).
    pub foreign_peer: u64,
    /// Datagrams dropped because the inbound queue was full.
    pub queue_dropped: u64,
    /// Datagrams longer than [`crate::MAX_DATAGRAM_LEN`], dropped unread.
    pub oversize: u64,
}

impl TrafficCounters {
    /// Sum of all kinds of bad incoming traffic.
    pub fn bad_total(&self) -> u64 {
        self.garbage_datagrams
            + self.unknown_msgid
            + self.parse_errors
            + self.wrong_target
            + self.wrong_sender
            + self.out_of_range
            + self.unsigned_rejected
            + self.bad_signature
            + self.replayed
            + self.foreign_peer
            + self.queue_dropped
            + self.oversize
    }

    /// Frames refused by the signing check.
    pub fn signing_rejected(&self) -> u64 {
        self.unsigned_rejected + self.bad_signature + self.replayed
    }

    pub fn add(&mut self, o: &TrafficCounters) {
        self.datagrams_in += o.datagrams_in;
        self.messages_in += o.messages_in;
        self.messages_out += o.messages_out;
        self.garbage_datagrams += o.garbage_datagrams;
        self.unknown_msgid += o.unknown_msgid;
        self.parse_errors += o.parse_errors;
        self.wrong_target += o.wrong_target;
        self.wrong_sender += o.wrong_sender;
        self.out_of_range += o.out_of_range;
        self.send_errors += o.send_errors;
        self.unsigned_rejected += o.unsigned_rejected;
        self.bad_signature += o.bad_signature;
        self.replayed += o.replayed;
        self.foreign_peer += o.foreign_peer;
        self.queue_dropped += o.queue_dropped;
        self.oversize += o.oversize;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn add_and_bad_total_cover_every_field() {
        // Each field set to a distinct power of two: a field missed by add or bad_total
        // shows up as a missing bit.
        let one = TrafficCounters {
            datagrams_in: 1,
            messages_in: 2,
            messages_out: 4,
            garbage_datagrams: 8,
            unknown_msgid: 16,
            parse_errors: 32,
            wrong_target: 64,
            wrong_sender: 128,
            out_of_range: 256,
            send_errors: 512,
            unsigned_rejected: 1024,
            bad_signature: 2048,
            replayed: 4096,
            foreign_peer: 8192,
            queue_dropped: 16384,
            oversize: 32768,
        };
        let mut sum = TrafficCounters::default();
        sum.add(&one);
        sum.add(&one);
        let json = serde_json_like(&sum);
        assert_eq!(
            json,
            serde_json_like(&one)
                .iter()
                .map(|v| v * 2)
                .collect::<Vec<_>>()
        );
        let bad = 8 + 16 + 32 + 64 + 128 + 256 + 1024 + 2048 + 4096 + 8192 + 16384 + 32768;
        assert_eq!(one.bad_total(), bad);
        assert_eq!(one.signing_rejected(), 1024 + 2048 + 4096);
    }

    fn serde_json_like(c: &TrafficCounters) -> Vec<u64> {
        vec![
            c.datagrams_in,
            c.messages_in,
            c.messages_out,
            c.garbage_datagrams,
            c.unknown_msgid,
            c.parse_errors,
            c.wrong_target,
            c.wrong_sender,
            c.out_of_range,
            c.send_errors,
            c.unsigned_rejected,
            c.bad_signature,
            c.replayed,
            c.foreign_peer,
            c.queue_dropped,
            c.oversize,
        ]
    }
}
