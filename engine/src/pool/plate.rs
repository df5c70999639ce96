//! Plate-like parts: thin and wide, lying on a face, their near outline below the
//! foreground's least height and their step down to the table only their thickness
//! (docs/ppf.md "Session 14", "Session 23").

/// A part is plate-like when its principal thickness is below this share of its
/// diameter...
pub const PLATE_THIN: f64 = 0.1;
/// ...and its principal width above this share.
pub const PLATE_WIDE: f64 = 0.3;
/// The least depth step (mm) that supports a plate-like part's outline
/// ([`super::PoolOptions::plate_edge_jump_rel`]): about twice the sensor's noise near the
/// table.
pub const PLATE_MIN_EDGE_JUMP_MM: f32 = 2.0;

/// The outline's supporting depth step (mm) for a part of plate thickness `thickness`
/// (`None`: not plate-like): `rel` of it, at least [`PLATE_MIN_EDGE_JUMP_MM`], at most
/// `jump` (the step for every other part, and for all with `rel` 0).
pub fn plate_edge_jump(thickness: Option<f32>, rel: f32, jump: f32) -> f32 {
    match thickness {
        Some(t) if rel > 0.0 => (rel * t).clamp(PLATE_MIN_EDGE_JUMP_MM.min(jump), jump),
        _ => jump,
    }
}

/// Whether a part whose principal extents are `e` (smallest first:
/// [`dcspose_vision::ppf::PpfModel::extents`]) and whose diameter is `diameter` is
/// plate-like ([`PLATE_THIN`], [`PLATE_WIDE`]).
pub fn plate_like(e: [f64; 3], diameter: f64) -> bool {
    e[0] < PLATE_THIN * diameter && e[1] > PLATE_WIDE * diameter
}
