//! Time of flight from raw TWR timestamps: AltDS-TWR durations and DW1000 single-sided TWR
//! counters.

pub use aoifusion_core::twr::{alt_ds_tof_paper_s, alt_ds_tof_s, ss_tof_s};
use aoifusion_core::units::{DW1000_TICK_S, SPEED_OF_LIGHT_MPS};

/// Difference b - a of two DW1000 timestamps logged modulo 2^32 (40-bit counters stored as
/// signed 32-bit), ticks. Valid while the true interval is under 2^32 ticks (67 ms).
pub fn dw1000_interval_ticks(a: f64, b: f64) -> f64 {
    let wrap = 4_294_967_296.0;
    (b - a).rem_euclid(wrap)
}

/// Single-sided TWR distance from the four raw DW1000 timestamps, m: round trip
/// (response rx - poll tx) at the initiator, reply (response tx - poll rx) at the responder,
/// no clock-offset correction.
pub fn ss_twr_distance_m(resp_rx: f64, poll_tx: f64, resp_tx: f64, poll_rx: f64) -> f64 {
    let round = dw1000_interval_ticks(poll_tx, resp_rx) * DW1000_TICK_S;
    let reply = dw1000_interval_ticks(poll_rx, resp_tx) * DW1000_TICK_S;
    SPEED_OF_LIGHT_MPS * ss_tof_s(round, reply, 0.0)
}

/// AltDS-TWR distance, m.
pub fn alt_ds_distance_m(raw: &aoifusion_core::TwrRaw) -> f64 {
    SPEED_OF_LIGHT_MPS * alt_ds_tof_s(raw)
}

#[cfg(test)]
mod tests {
    use super::*;
    use aoifusion_core::TwrRaw;

    #[test]
    fn alt_ds_is_exact_without_drift_and_robust_with_it() {
        let tof = 100.0 / SPEED_OF_LIGHT_MPS;
        let reply = 3e-4;
        let raw = TwrRaw {
            ra_s: 2.0 * tof + reply,
            rb_s: 2.0 * tof + reply,
            da_s: reply,
            db_s: reply,
        };
        assert!((alt_ds_tof_s(&raw) - tof).abs() < 1e-15);
        assert!((alt_ds_tof_paper_s(&raw) - tof).abs() < 1e-15);
        // 20 ppm on one clock: single-sided would be off by reply * 20e-6 / 2 * c = 0.9 m
        let (ea, eb) = (20e-6, -5e-6);
        let raw = TwrRaw {
            ra_s: (2.0 * tof + reply) * (1.0 + ea),
            rb_s: (2.0 * tof + reply) * (1.0 + eb),
            da_s: reply * (1.0 + ea),
            db_s: reply * (1.0 + eb),
        };
        let d = alt_ds_tof_s(&raw) * SPEED_OF_LIGHT_MPS;
        assert!((d - 100.0).abs() < 0.01, "{d}");
        let ss = ss_tof_s(raw.ra_s, raw.db_s, 0.0) * SPEED_OF_LIGHT_MPS;
        assert!(
            (ss - 100.0).abs() > 0.5,
            "single-sided should suffer from drift: {ss}"
        );
    }

    #[test]
    fn interval_handles_wrap() {
        assert_eq!(
            dw1000_interval_ticks(-1554404436.0, -1482294179.0),
            72110257.0
        );
        assert_eq!(
            dw1000_interval_ticks(2_147_483_000.0, -2_147_483_000.0),
            1296.0
        );
    }
}
