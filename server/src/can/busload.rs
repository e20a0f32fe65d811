//! Bus-load arithmetic for classic CAN with 11-bit ids (docs/design.md §5): how much of the bus one
//! control cycle of this protocol takes, nominal and with worst-case bit stuffing, so a rate that
//! would overload the bus is refused with the figures that show why.

use super::codec::{RPDO1_LEN, TPDO1_LEN};

/// Largest worst-case load accepted, fraction of the bit rate.
pub const MAX_WORST_LOAD: f64 = 0.80;

/// Bits of a standard-id data frame with `n` data bytes, including the 3-bit interframe space:
/// SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 + CRC delim 1 + ACK 2 + EOF 7
/// + IFS 3 = 47 + 8n.
pub fn frame_bits_nominal(n: usize) -> u32 {
    47 + 8 * n as u32
}

/// The same with worst-case stuffing: one stuff bit per 4 bits after the first of the 34 + 8n
/// bits from SOF to the end of the CRC, ⌊(34 + 8n − 1)/4⌋ (8 bytes: 111 → 135 bits).
pub fn frame_bits_worst(n: usize) -> u32 {
    let stuffed = 34 + 8 * n as u32;
    frame_bits_nominal(n) + (stuffed - 1) / 4
}

/// The traffic this protocol puts on the bus.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BusLoad {
    /// Control (SYNC) rate, Hz.
    pub rate_hz: f64,
    /// Nodes on the bus.
    pub nodes: usize,
    /// Bit rate, bit/s.
    pub bitrate: f64,
    /// Heartbeat period, s.
    pub heartbeat_s: f64,
    /// Bits per control cycle, nominal.
    pub cycle_bits_nominal: u32,
    /// Bits per control cycle, worst-case stuffing.
    pub cycle_bits_worst: u32,
    /// Heartbeat bits per second (nodes + master), worst case.
    pub heartbeat_bits_per_s_worst: f64,
    /// Load fraction, nominal (no stuffing).
    pub nominal: f64,
    /// Load fraction, worst case.
    pub worst: f64,
}

impl BusLoad {
    /// The load of `nodes` segment nodes at `rate_hz` on a bus of `bitrate` bit/s: per cycle one
    /// SYNC (0 bytes), one RPDO1 and one TPDO1 per node; plus heartbeats (1 byte) of every node
    /// and the master each `heartbeat_s`.
    pub fn compute(rate_hz: f64, nodes: usize, bitrate: f64, heartbeat_s: f64) -> Self {
        let n = nodes as u32;
        let cycle_nominal = frame_bits_nominal(0)
            + n * (frame_bits_nominal(RPDO1_LEN) + frame_bits_nominal(TPDO1_LEN));
        let cycle_worst =
            frame_bits_worst(0) + n * (frame_bits_worst(RPDO1_LEN) + frame_bits_worst(TPDO1_LEN));
        let hb_rate = (nodes + 1) as f64 / heartbeat_s;
        let hb_nominal = hb_rate * f64::from(frame_bits_nominal(1));
        let hb_worst = hb_rate * f64::from(frame_bits_worst(1));
        Self {
            rate_hz,
            nodes,
            bitrate,
            heartbeat_s,
            cycle_bits_nominal: cycle_nominal,
            cycle_bits_worst: cycle_worst,
            heartbeat_bits_per_s_worst: hb_worst,
            nominal: (rate_hz * f64::from(cycle_nominal) + hb_nominal) / bitrate,
            worst: (rate_hz * f64::from(cycle_worst) + hb_worst) / bitrate,
        }
    }

    /// Highest control rate whose worst case stays within [`MAX_WORST_LOAD`], Hz.
    pub fn max_rate_hz(&self) -> f64 {
        (MAX_WORST_LOAD * self.bitrate - self.heartbeat_bits_per_s_worst)
            / f64::from(self.cycle_bits_worst)
    }

    /// The arithmetic in one paragraph, for the start-up log and the refusal message.
    pub fn explain(&self) -> String {
        let sync = (frame_bits_nominal(0), frame_bits_worst(0));
        let rpdo = (frame_bits_nominal(RPDO1_LEN), frame_bits_worst(RPDO1_LEN));
        let tpdo = (frame_bits_nominal(TPDO1_LEN), frame_bits_worst(TPDO1_LEN));
        format!(
            "CAN bus load at {rate:.0} Hz: {nom:.1} % nominal, {worst:.1} % worst case \
             (limit {lim:.0} %, max rate {max:.0} Hz). Per cycle: SYNC {s0}-{s1} bit + {n} × \
             (RPDO1 {rl} B {r0}-{r1} bit + TPDO1 {tl} B {t0}-{t1} bit) = {c0}-{c1} bit × {rate:.0} Hz; \
             heartbeats {hb} × {hbr:.0} Hz × {h0}-{h1} bit; at {br:.0} kbit/s",
            rate = self.rate_hz,
            nom = 100.0 * self.nominal,
            worst = 100.0 * self.worst,
            lim = 100.0 * MAX_WORST_LOAD,
            max = self.max_rate_hz().floor(),
            s0 = sync.0,
            s1 = sync.1,
            n = self.nodes,
            rl = RPDO1_LEN,
            r0 = rpdo.0,
            r1 = rpdo.1,
            tl = TPDO1_LEN,
            t0 = tpdo.0,
            t1 = tpdo.1,
            c0 = self.cycle_bits_nominal,
            c1 = self.cycle_bits_worst,
            hb = self.nodes + 1,
            hbr = 1.0 / self.heartbeat_s,
            h0 = frame_bits_nominal(1),
            h1 = frame_bits_worst(1),
            br = self.bitrate / 1000.0,
        )
    }

    /// `Ok` when the worst case fits under [`MAX_WORST_LOAD`], else the arithmetic as the error.
    pub fn check(&self) -> Result<(), String> {
        if self.worst <= MAX_WORST_LOAD {
            Ok(())
        } else {
            Err(format!(
                "refused: worst-case bus load above {:.0} %. {}",
                100.0 * MAX_WORST_LOAD,
                self.explain()
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_bits_match_the_textbook() {
        assert_eq!((frame_bits_nominal(8), frame_bits_worst(8)), (111, 135));
        assert_eq!((frame_bits_nominal(0), frame_bits_worst(0)), (47, 55));
    }

    #[test]
    fn rates_of_the_design() {
        let at = |hz| BusLoad::compute(hz, 6, 1e6, 0.020);
        let l200 = at(200.0);
        // 47 + 6 × (95 + 111) = 1283 bit nominal, 55 + 6 × (115 + 135) = 1555 worst.
        assert_eq!(
            (l200.cycle_bits_nominal, l200.cycle_bits_worst),
            (1283, 1555)
        );
        assert!((0.25..0.35).contains(&l200.worst), "{}", l200.explain());
        assert!(l200.check().is_ok());
        // 500 Hz: 500 × 1555 + 7 × 50 × 65 = 800,250 bit/s, just over 80 %: refused.
        let l500 = at(500.0);
        assert!(l500.check().is_err(), "{}", l500.explain());
        assert!((0.80..0.81).contains(&l500.worst));
        let e = at(1000.0).check().unwrap_err();
        assert!(e.contains("refused") && e.contains("1000 Hz"), "{e}");
        let max = l200.max_rate_hz();
        assert!(at(max).worst <= MAX_WORST_LOAD + 1e-12 && at(max + 1.0).check().is_err());
    }
}
