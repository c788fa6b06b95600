//! The arithmetic of a stored panel: how many entries and bytes an m × ne front leaves in
//! the factor (the analysis predicts with it, the store allocates with it).

/// Entries of the lower trapezoid of an m × ne panel (diagonal included).
pub fn trapezoid_entries(m: usize, ne: usize) -> u64 {
    (ne * (ne + 1) / 2 + ne * (m - ne)) as u64
}

/// Column width of the blocks in which a panel is stored.
pub const PANEL_BLOCK: usize = 64;

/// Stored entries of an m × ne panel: L's lower trapezoid (diagonal included), nothing
/// more. It is kept in column blocks of [`PANEL_BLOCK`] columns, one after the other; a
/// block of w columns starting at column j₀ holds first the rows below its diagonal block
/// (an (m − j₀ − w) × w column-major rectangle, the operand of the solves' products), then
/// its diagonal block's lower triangle packed by columns (w(w+1)/2 entries).
pub fn panel_len(m: usize, ne: usize) -> usize {
    trapezoid_entries(m, ne) as usize
}

/// Bytes of the panel an m × ne front leaves in the factor ([`FrontFactor::bytes`](crate::store::FrontFactor::bytes) with ne
/// pivots of their own: no 2×2 pivots).
pub fn panel_bytes(m: usize, ne: usize) -> u64 {
    (8 * panel_len(m, ne) + 4 * m + 8 * ne) as u64
}
