//! The driver's serial side: the pseudo-terminals' input, their closes, and the transmits
//! they take (whole, or dropped when the host does not read).

use super::*;

impl Driver {
    pub fn add_serial(&mut self, out: SerialOut) -> u32 {
        self.serial.push(out);
        (self.serial.len() - 1) as u32
    }

    pub fn on_serial(&mut self, index: u32, data: &[u8]) {
        let now = self.now();
        self.counters.stream_chunks_in += 1;
        self.counters.bytes_in += data.len() as u64;
        self.counters.serial.count_in(data.len());
        self.refresh_plant(now);
        self.dialect.handle_stream(now, Peer::Serial(index), data);
        self.drain(now);
    }

    /// The host closed the port: the dialect forgets it, the port forgets its replies.
    pub fn on_serial_closed(&mut self, index: u32) {
        let now = self.now();
        self.counters.serial_closes += 1;
        self.dialect.handle_disconnect(now, Peer::Serial(index));
        self.drain(now);
        if let Some(s) = self.serial.get_mut(index as usize) {
            if let Err(e) = s.reset() {
                self.counters.send_errors += 1;
                self.log.io.log(now, "io", Level::WARN, || {
                    format!("serial:{index} cannot drop the previous host's unread replies: {e}")
                });
            }
        }
    }

    pub fn serial_pending(&self, index: u32) -> bool {
        self.serial
            .get(index as usize)
            .is_some_and(SerialOut::has_pending)
    }

    pub fn on_serial_writable(&mut self, index: u32) {
        let now = self.now();
        if let Some(s) = self.serial.get_mut(index as usize) {
            if let Err(e) = s.flush_pending() {
                self.counters.send_errors += 1;
                self.log.io.log(now, "io", Level::WARN, || {
                    format!("serial:{index} write: {e}")
                });
            }
        }
    }

    pub(super) fn send_serial(&mut self, now: Instant, index: u32, payload: &[u8]) {
        let Some(port) = self.serial.get_mut(index as usize) else {
            self.counters.send_errors += 1;
            return;
        };
        match port.send(payload) {
            Ok(SendOutcome::Sent) => {
                self.counters.stream_writes_out += 1;
                self.counters.bytes_out += payload.len() as u64;
                self.counters.serial.count_out(payload.len());
            }
            Ok(SendOutcome::Dropped) => {
                self.counters.serial_dropped += 1;
                self.counters.send_errors += 1;
                self.log.io.log(now, "io", Level::WARN, || {
                    format!("serial:{index}: the host does not read its port: reply dropped")
                });
            }
            Err(e) => {
                self.counters.send_errors += 1;
                self.log.io.log(now, "io", Level::WARN, || {
                    format!("serial:{index} write: {e}")
                });
            }
        }
    }
}
