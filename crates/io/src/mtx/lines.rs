//! The entry lines of a Matrix Market file, parsed from bytes: `i j [value]` per line,
//! checked against the header's dimensions and triangle.

/// Entries parsed from a file (0-based indices).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Triplets {
    pub rows: Vec<usize>,
    pub cols: Vec<usize>,
    pub vals: Vec<f64>,
}

/// What the entry parser expects on each line.
#[derive(Clone, Copy)]
pub(crate) struct LineFormat {
    pub nrows: usize,
    pub ncols: usize,
    pub value: bool,
    /// reject entries above the diagonal (symmetric files store the lower triangle)
    pub lower_only: bool,
    /// swap row and column (files that store the upper triangle, e.g. CalculiX)
    pub transpose: bool,
}

#[inline]
fn skip_ws(b: &[u8], mut p: usize) -> usize {
    while p < b.len() && (b[p] == b' ' || b[p] == b'\t' || b[p] == b'\r') {
        p += 1;
    }
    p
}

#[inline]
fn parse_uint(b: &[u8], p: usize) -> Option<(u64, usize)> {
    let mut q = p;
    let mut v: u64 = 0;
    while q < b.len() && b[q].is_ascii_digit() {
        v = v.checked_mul(10)?.checked_add((b[q] - b'0') as u64)?;
        q += 1;
    }
    if q == p {
        None
    } else {
        Some((v, q))
    }
}

#[inline]
fn parse_f64(b: &[u8], p: usize) -> Option<(f64, usize)> {
    let mut q = p;
    while q < b.len() && !matches!(b[q], b' ' | b'\t' | b'\r' | b'\n') {
        q += 1;
    }
    if q == p {
        return None;
    }
    // ASCII was checked by the caller's token scan; std's parser (Eisel–Lemire) is exact
    let s = std::str::from_utf8(&b[p..q]).ok()?;
    let s = s.strip_prefix('+').unwrap_or(s);
    let v: f64 = s.parse().ok().or_else(|| s.replace(['d', 'D'], "e").parse().ok())?;
    Some((v, q))
}

/// Parses entry lines of `b` (complete lines only) into `out`. On error returns the
/// 0-based line index within `b` and the message. Returns the number of lines seen.
pub(crate) fn parse_lines(b: &[u8], fmt: LineFormat, out: &mut Triplets) -> Result<u64, (u64, String)> {
    let mut p = 0;
    let mut line = 0u64;
    while p < b.len() {
        let start = skip_ws(b, p);
        if start >= b.len() {
            break;
        }
        if b[start] == b'\n' || b[start] == b'%' {
            // blank or comment line
            p = match b[start..].iter().position(|&c| c == b'\n') {
                Some(k) => start + k + 1,
                None => b.len(),
            };
            line += 1;
            continue;
        }
        let (i, q) = parse_uint(b, start).ok_or((line, "expected a row index (a positive integer)".to_string()))?;
        let q1 = skip_ws(b, q);
        if q1 == q {
            return Err((line, "expected whitespace after the row index".into()));
        }
        let (j, q) = parse_uint(b, q1).ok_or((line, "expected a column index (a positive integer)".to_string()))?;
        let mut q = skip_ws(b, q);
        let v = if fmt.value {
            let (v, q2) = parse_f64(b, q).ok_or((line, "expected a value".to_string()))?;
            q = skip_ws(b, q2);
            if !v.is_finite() {
                return Err((line, format!("value {v} is not finite")));
            }
            v
        } else {
            1.0
        };
        if q < b.len() && b[q] != b'\n' {
            return Err((line, "unexpected text after the entry".into()));
        }
        let (i, j) = if fmt.transpose { (j, i) } else { (i, j) };
        if i == 0 || j == 0 {
            return Err((line, "indices are 1-based: 0 is not a valid index".into()));
        }
        if i as usize > fmt.nrows || j as usize > fmt.ncols {
            return Err((line, format!("entry ({i}, {j}) is outside the {} × {} matrix", fmt.nrows, fmt.ncols)));
        }
        if fmt.lower_only && j > i {
            return Err((
                line,
                format!("entry ({i}, {j}) is above the diagonal in a symmetric file (only the lower triangle may be stored)"),
            ));
        }
        out.rows.push(i as usize - 1);
        out.cols.push(j as usize - 1);
        out.vals.push(v);
        p = q + 1;
        line += 1;
    }
    Ok(line)
}
