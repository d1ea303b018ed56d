//! Two-way-ranging time-of-flight formulas (pure math; shared by the simulator and the
//! preprocessing).

use crate::TwrRaw;

/// AltDS-TWR time of flight (Neirynck et al. 2016), s:
/// T_f = (Ra Rb - Da Db) / (Ra + Rb + Da + Db).
///
/// The paper writes the denominator as 2 (Ra + Da); the two agree when Ra + Da = Rb + Db,
/// which holds up to clock drift. This exact form cancels first-order clock drift.
pub fn alt_ds_tof_s(r: &TwrRaw) -> f64 {
    (r.ra_s * r.rb_s - r.da_s * r.db_s) / (r.ra_s + r.rb_s + r.da_s + r.db_s)
}

/// The paper's printed AltDS-TWR variant, s: T_f = (Ra Rb - Da Db) / (2 (Ra + Da)).
pub fn alt_ds_tof_paper_s(r: &TwrRaw) -> f64 {
    (r.ra_s * r.rb_s - r.da_s * r.db_s) / (2.0 * (r.ra_s + r.da_s))
}

/// Single-sided TWR time of flight, s: T_f = (T_round - T_reply) / 2, with an optional
/// responder clock offset (fraction) that corrects the reply time: T_reply (1 - offset).
pub fn ss_tof_s(round_s: f64, reply_s: f64, responder_clock_offset: f64) -> f64 {
    (round_s - reply_s * (1.0 - responder_clock_offset)) / 2.0
}
