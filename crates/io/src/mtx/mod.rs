//! Matrix Market `coordinate` files (optionally gzip-compressed), read in parallel.
//!
//! ```
//! use femor_distmat::Comm;
//! use femor_io::mtx;
//! let dir = std::env::temp_dir().join(format!("mtx-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! let p = dir.join("a.mtx");
//! std::fs::write(&p, "%%MatrixMarket matrix coordinate real symmetric\n2 2 2\n1 1 4.0\n2 1 -1.5\n").unwrap();
//! let comm = Comm::single();
//! let a = mtx::read_matrix(&comm, &p, mtx::Triangle::Both).unwrap();
//! assert_eq!(a.row(0).collect::<Vec<_>>(), vec![(0, 4.0), (1, -1.5)]);
//! ```
//!
//! The parser is hand-written over bytes: no regular expressions, no allocation per line.
//! Under MPI every rank parses its own byte range of an uncompressed file (ranges are cut
//! at line ends), and the entries travel to the ranks owning their rows; no rank holds
//! the whole matrix. A gzip stream cannot be entered in the middle, so for `.gz` every
//! rank decompresses the stream and parses only its share of the entry lines.
//!
//! Every error names the file and the line.

use std::fs::File;
use std::io::{BufWriter, Read, Seek, SeekFrom, Write};
use std::path::Path;

use femor_distmat::{Comm, DistCsr, ReduceOp, RowMap};

use crate::IoError;

mod lines;
#[cfg(test)]
mod tests;

pub use lines::Triplets;
pub(crate) use lines::{parse_lines, LineFormat};

/// Largest number of rows or columns accepted (row pointers alone would need 128 GiB).
pub const MAX_DIMENSION: usize = 1 << 34;

/// Value type of a coordinate file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Field {
    Real,
    Integer,
    Pattern,
}

/// Symmetry of a coordinate file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Symmetry {
    General,
    Symmetric,
}

/// What to build from a symmetric file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Triangle {
    /// both triangles (the form femor computes with)
    Both,
    /// the stored (lower) triangle only
    Lower,
}

/// The header of a Matrix Market file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MtxHeader {
    pub field: Field,
    pub symmetry: Symmetry,
    pub nrows: usize,
    pub ncols: usize,
    pub nnz: u64,
    /// lines before the first entry (banner, comments, size line)
    pub header_lines: u64,
    /// byte offset of the first entry in the (decompressed) stream
    pub data_offset: u64,
    pub gzip: bool,
}

fn ioe(path: &Path, e: std::io::Error) -> IoError {
    if e.kind() == std::io::ErrorKind::UnexpectedEof
        || e.to_string().contains("corrupt deflate")
        || e.to_string().contains("invalid gzip")
    {
        return IoError::Format {
            path: path.display().to_string(),
            msg: format!("the gzip stream is truncated or corrupt ({e})"),
        };
    }
    IoError::Io { path: path.display().to_string(), cause: e }
}

fn perr(path: &Path, line: u64, msg: impl Into<String>) -> IoError {
    IoError::Parse { path: path.display().to_string(), line, msg: msg.into() }
}

fn is_gzip(path: &Path) -> Result<bool, IoError> {
    let mut f = open_file(path)?;
    let mut magic = [0u8; 2];
    let n = f.read(&mut magic).map_err(|e| ioe(path, e))?;
    Ok(n == 2 && magic == [0x1f, 0x8b])
}

fn open_file(path: &Path) -> Result<File, IoError> {
    if path.is_dir() {
        return Err(IoError::Format { path: path.display().to_string(), msg: "is a directory, not a file".into() });
    }
    File::open(path).map_err(|e| ioe(path, e))
}

/// A reader of the whole (decompressed) stream.
fn stream(path: &Path) -> Result<Box<dyn Read>, IoError> {
    let f = open_file(path)?;
    if is_gzip(path)? {
        Ok(Box::new(flate2::read::MultiGzDecoder::new(std::io::BufReader::with_capacity(1 << 20, f))))
    } else {
        Ok(Box::new(std::io::BufReader::with_capacity(1 << 20, f)))
    }
}

/// Reads the banner, comments and size line.
pub fn read_header(path: &Path) -> Result<MtxHeader, IoError> {
    let gzip = is_gzip(path)?;
    let mut r = stream(path)?;
    let mut buf = Vec::new();
    let mut chunk = vec![0u8; 1 << 16];
    let mut line_no = 0u64;
    let mut pos = 0usize;
    let mut banner: Option<(Field, Symmetry)> = None;
    loop {
        // next line from buf, refilling as needed
        let nl = loop {
            if let Some(k) = buf[pos..].iter().position(|&b| b == b'\n') {
                break Some(pos + k);
            }
            let n = r.read(&mut chunk).map_err(|e| ioe(path, e))?;
            if n == 0 {
                break None;
            }
            buf.extend_from_slice(&chunk[..n]);
        };
        let end = nl.unwrap_or(buf.len());
        if nl.is_none() && end == pos {
            return Err(if line_no == 0 {
                perr(path, 1, "empty file")
            } else {
                perr(path, line_no + 1, "the file ends before the size line")
            });
        }
        line_no += 1;
        let line = std::str::from_utf8(&buf[pos..end]).map_err(|_| perr(path, line_no, "not valid text"))?.trim_end_matches('\r');
        let next = if nl.is_some() { end + 1 } else { end };
        if line_no == 1 {
            banner = Some(parse_banner(line).map_err(|m| perr(path, 1, m))?);
        } else if line.starts_with('%') || line.trim().is_empty() {
            // comment
        } else {
            let mut it = line.split_ascii_whitespace();
            let mut num = |what: &str| -> Result<u64, IoError> {
                it.next()
                    .ok_or_else(|| perr(path, line_no, format!("size line: missing {what}")))?
                    .parse::<u64>()
                    .map_err(|_| perr(path, line_no, format!("size line: {what} is not a non-negative integer")))
            };
            let nrows = num("row count")? as usize;
            let ncols = num("column count")? as usize;
            let nnz = num("entry count")?;
            if it.next().is_some() {
                return Err(perr(path, line_no, "size line: expected `rows columns entries`"));
            }
            if nrows > MAX_DIMENSION || ncols > MAX_DIMENSION {
                return Err(perr(
                    path,
                    line_no,
                    format!("size {nrows} × {ncols} exceeds femor's limit of {MAX_DIMENSION} rows or columns"),
                ));
            }
            let (field, symmetry) = banner.unwrap();
            if symmetry == Symmetry::Symmetric && nrows != ncols {
                return Err(perr(path, line_no, format!("a symmetric matrix must be square, not {nrows} × {ncols}")));
            }
            return Ok(MtxHeader { field, symmetry, nrows, ncols, nnz, header_lines: line_no, data_offset: next as u64, gzip });
        }
        pos = next;
    }
}

fn parse_banner(line: &str) -> Result<(Field, Symmetry), String> {
    let w: Vec<String> = line.split_ascii_whitespace().map(|s| s.to_ascii_lowercase()).collect();
    if w.first().map(|s| s.as_str()) != Some("%%matrixmarket") {
        return Err("missing `%%MatrixMarket` banner: not a Matrix Market file".into());
    }
    if w.len() != 5 || w[1] != "matrix" {
        return Err(format!("banner must be `%%MatrixMarket matrix coordinate <field> <symmetry>`, got {line:?}"));
    }
    if w[2] != "coordinate" {
        return Err(format!("only `coordinate` storage is supported, not {:?}", w[2]));
    }
    let field = match w[3].as_str() {
        "real" | "double" => Field::Real,
        "integer" => Field::Integer,
        "pattern" => Field::Pattern,
        f => return Err(format!("field {f:?} is not supported (real, integer, pattern)")),
    };
    let sym = match w[4].as_str() {
        "general" => Symmetry::General,
        "symmetric" => Symmetry::Symmetric,
        s => return Err(format!("symmetry {s:?} is not supported (general, symmetric)")),
    };
    Ok((field, sym))
}

/// This rank's share of the entry lines: (local triplets, lines seen, first error as
/// (local line index, message)).
type Share = (Triplets, u64, Option<(u64, String)>);

/// Parses this rank's byte range of an uncompressed file in blocks.
fn parse_plain_share(comm: &Comm, path: &Path, data_offset: u64, fmt: LineFormat) -> Result<Share, IoError> {
    let mut f = open_file(path)?;
    let size = f.metadata().map_err(|e| ioe(path, e))?.len();
    let (r, p) = (comm.rank() as u64, comm.size() as u64);
    let span = size.saturating_sub(data_offset);
    let mut start = data_offset + span * r / p;
    let end_nominal = data_offset + span * (r + 1) / p;
    // a range starts and ends at the first line start at or after its nominal bounds: the
    // end of one rank's range is the start of the next one's, so every line is parsed once
    if r > 0 {
        start = line_start_at_or_after(&mut f, path, start, data_offset, size)?;
    }
    let end = if r + 1 == p { size } else { line_start_at_or_after(&mut f, path, end_nominal, data_offset, size)? };
    let mut out = Triplets::default();
    let mut lines = 0u64;
    if start >= end {
        return Ok((out, 0, None));
    }
    f.seek(SeekFrom::Start(start)).map_err(|e| ioe(path, e))?;
    let mut remaining = end - start;
    let block = 32usize << 20;
    let mut buf: Vec<u8> = Vec::with_capacity(block + 4096);
    let mut tmp = vec![0u8; block];
    while remaining > 0 || !buf.is_empty() {
        let want = (remaining as usize).min(block);
        if want > 0 {
            f.read_exact(&mut tmp[..want]).map_err(|e| ioe(path, e))?;
            remaining -= want as u64;
            buf.extend_from_slice(&tmp[..want]);
        }
        let cut = if remaining == 0 { buf.len() } else { buf.iter().rposition(|&b| b == b'\n').map(|k| k + 1).unwrap_or(0) };
        match parse_lines(&buf[..cut], fmt, &mut out) {
            Ok(n) => lines += n,
            Err((l, m)) => return Ok((out, lines, Some((lines + l, m)))),
        }
        buf.drain(..cut);
        if remaining == 0 {
            break;
        }
    }
    Ok((out, lines, None))
}

/// `pos` when a line starts there (the data's first byte, or one after a newline), else
/// the start of the next line (or `size`).
fn line_start_at_or_after(f: &mut File, path: &Path, pos: u64, data_offset: u64, size: u64) -> Result<u64, IoError> {
    if pos <= data_offset {
        return Ok(data_offset);
    }
    if pos >= size {
        return Ok(size);
    }
    let mut probe = [0u8; 1];
    f.seek(SeekFrom::Start(pos - 1)).map_err(|e| ioe(path, e))?;
    f.read_exact(&mut probe).map_err(|e| ioe(path, e))?;
    if probe[0] == b'\n' {
        Ok(pos)
    } else {
        next_line_start_from(f, path, pos, size)
    }
}

/// The offset just past the first newline at or after `from` (or `size`).
fn next_line_start_from(f: &mut File, path: &Path, from: u64, size: u64) -> Result<u64, IoError> {
    if from >= size {
        return Ok(size);
    }
    f.seek(SeekFrom::Start(from)).map_err(|e| ioe(path, e))?;
    let mut buf = [0u8; 4096];
    let mut pos = from;
    loop {
        let n = f.read(&mut buf).map_err(|e| ioe(path, e))?;
        if n == 0 {
            return Ok(size);
        }
        if let Some(k) = buf[..n].iter().position(|&b| b == b'\n') {
            return Ok(pos + k as u64 + 1);
        }
        pos += n as u64;
    }
}

/// Every rank decompresses the stream and parses the entry lines of its share.
fn parse_gzip_share(comm: &Comm, path: &Path, header: &MtxHeader, fmt: LineFormat) -> Result<Share, IoError> {
    let mut r = stream(path)?;
    let (rank, p) = (comm.rank() as u64, comm.size() as u64);
    let lo = header.nnz * rank / p;
    let hi = header.nnz * (rank + 1) / p;
    let mut skip = header.data_offset as usize;
    let mut out = Triplets::default();
    let mut buf: Vec<u8> = Vec::with_capacity(1 << 23);
    let mut tmp = vec![0u8; 1 << 22];
    let mut line = 0u64; // entry lines seen so far (all ranks' shares)
    let mut eof = false;
    while !eof {
        let n = r.read(&mut tmp).map_err(|e| ioe(path, e))?;
        if n == 0 {
            eof = true;
        }
        let mut data = &tmp[..n];
        if skip > 0 {
            let s = skip.min(data.len());
            data = &data[s..];
            skip -= s;
        }
        buf.extend_from_slice(data);
        let cut = if eof { buf.len() } else { buf.iter().rposition(|&b| b == b'\n').map(|k| k + 1).unwrap_or(0) };
        // split the block at the lines of this rank's share; everyone parses all lines of
        // its share only, counting the others' with a newline scan
        let block = &buf[..cut];
        let mut pos = 0;
        while pos < block.len() {
            let nl = block[pos..].iter().position(|&b| b == b'\n').map(|k| pos + k + 1).unwrap_or(block.len());
            if line >= lo && line < hi {
                // find the end of this rank's lines inside the block in one go
                let mut end = nl;
                let mut l = line + 1;
                while l < hi && end < block.len() {
                    end = block[end..].iter().position(|&b| b == b'\n').map(|k| end + k + 1).unwrap_or(block.len());
                    l += 1;
                }
                match parse_lines(&block[pos..end], fmt, &mut out) {
                    Ok(k) => line += k,
                    Err((el, m)) => return Ok((out, line - lo, Some((line - lo + el, m)))),
                }
                pos = end;
            } else {
                line += 1;
                pos = nl;
            }
        }
        buf.drain(..cut);
    }
    let seen = line.min(hi).saturating_sub(lo);
    Ok((out, seen, None))
}

/// Parses the entries of `path` on every rank (collective): each rank returns its share.
/// The global entry count is checked against the size line (unless `nnz == u64::MAX`). `transpose` swaps row and
/// column of every entry as read.
pub(crate) fn read_shares(
    comm: &Comm,
    path: &Path,
    header: &MtxHeader,
    lower_only: bool,
    transpose: bool,
) -> Result<Triplets, IoError> {
    let fmt =
        LineFormat { nrows: header.nrows, ncols: header.ncols, value: header.field != Field::Pattern, lower_only, transpose };
    let parsed = if header.gzip {
        parse_gzip_share(comm, path, header, fmt)
    } else {
        parse_plain_share(comm, path, header.data_offset, fmt)
    };
    // agree on failure before any further collective
    let ok = parsed.as_ref().map(|p| p.2.is_none()).unwrap_or(false);
    let io_ok = parsed.is_ok();
    if !comm.all_ok(io_ok) {
        parsed?;
        return Err(IoError::Invalid(format!("{}: another rank could not read the file", path.display())));
    }
    let (trip, lines, err) = parsed?;
    let (before, _) = comm.exscan_sum(if header.gzip { 0 } else { lines });
    // gzip shares are counted in entry lines; plain shares in all lines of the byte range
    let base = if header.gzip { header.nnz * comm.rank() as u64 / comm.size() as u64 } else { before };
    if !comm.all_ok(ok) {
        // the ranks' byte ranges are in file order, so the lowest failed rank holds the
        // first bad line: every rank reports its line and reason
        let mine = err.as_ref().map(|(l, m)| format!("{}\n{m}", header.header_lines + base + l + 1));
        let (rank, first) = comm.first_failure(mine.as_deref()).unwrap_or_default();
        let (line, msg) = first.split_once('\n').unwrap_or(("0", first.as_str()));
        let e = perr(path, line.parse().unwrap_or(0), msg);
        return Err(if rank == comm.rank() { e } else { IoError::OnOtherRank { rank, message: e.to_string() } });
    }
    let count = comm.allreduce(trip.rows.len() as u64, ReduceOp::Sum);
    // u64::MAX: a format without an entry count (CalculiX matrix storage)
    if header.nnz != u64::MAX && count != header.nnz {
        let last = header.header_lines + comm.allreduce(lines, ReduceOp::Sum);
        return Err(perr(
            path,
            last,
            format!(
                "the size line announces {} entries, the file holds {count}{}",
                header.nnz,
                if count < header.nnz { " (truncated?)" } else { "" }
            ),
        ));
    }
    Ok(trip)
}

/// Parses the file's entries, each rank its share (collective): header and 0-based
/// triplets as stored (a symmetric file's lower triangle).
pub fn read_triplets(comm: &Comm, path: &Path) -> Result<(MtxHeader, Triplets), IoError> {
    let header = read_header(path)?;
    let t = read_shares(comm, path, &header, header.symmetry == Symmetry::Symmetric, false)?;
    Ok((header, t))
}

/// Reads a matrix into a row-distributed CSR on a uniform row map (collective). For a
/// symmetric file, `Triangle::Both` mirrors the stored lower triangle.
pub fn read_matrix(comm: &Comm, path: &Path, tri: Triangle) -> Result<DistCsr, IoError> {
    Ok(read_matrix_counted(comm, path, tri)?.0)
}

/// [`read_matrix`], with the number of entries that repeated an earlier (row, column) and
/// were summed into it (as every Matrix Market reader does). Collective.
pub fn read_matrix_counted(comm: &Comm, path: &Path, tri: Triangle) -> Result<(DistCsr, u64), IoError> {
    let header = read_header(path)?;
    let rows = RowMap::uniform(header.nrows, comm.size());
    let cols = RowMap::uniform(header.ncols, comm.size());
    read_matrix_with_counted(comm, path, &header, tri, rows, cols)
}

/// [`read_matrix`] with a parsed header and given row and column maps.
pub fn read_matrix_with(
    comm: &Comm,
    path: &Path,
    header: &MtxHeader,
    tri: Triangle,
    rows: RowMap,
    cols: RowMap,
) -> Result<DistCsr, IoError> {
    Ok(read_matrix_with_counted(comm, path, header, tri, rows, cols)?.0)
}

/// [`read_matrix_with`] and the count of summed duplicate entries.
fn read_matrix_with_counted(
    comm: &Comm,
    path: &Path,
    header: &MtxHeader,
    tri: Triangle,
    rows: RowMap,
    cols: RowMap,
) -> Result<(DistCsr, u64), IoError> {
    let sym = header.symmetry == Symmetry::Symmetric;
    let t = read_shares(comm, path, header, sym, false)?;
    let stored = DistCsr::from_triplets(comm, rows, cols, &t.rows, &t.cols, &t.vals)?;
    let entries = comm.allreduce(t.rows.len() as u64, ReduceOp::Sum);
    drop(t);
    let duplicates = entries.saturating_sub(stored.global_nnz(comm));
    if sym && tri == Triangle::Both {
        return Ok((expand_lower(comm, &stored)?, duplicates));
    }
    Ok((stored, duplicates))
}

/// Both triangles of a symmetric matrix from its stored lower triangle (collective).
pub(crate) fn expand_lower(comm: &Comm, lower: &DistCsr) -> Result<DistCsr, femor_distmat::DistError> {
    let mut indptr = vec![0usize];
    let mut cols = Vec::with_capacity(lower.local_nnz());
    let mut vals = Vec::with_capacity(lower.local_nnz());
    for i in 0..lower.local_nrows() {
        for (j, v) in lower.row(i) {
            cols.push(j);
            vals.push(v);
        }
        indptr.push(cols.len());
    }
    DistCsr::from_lower_rows(comm, lower.row_map().clone(), &indptr, &cols, &vals)
}

/// Writes a matrix (collective): a symmetric one as its lower triangle with the
/// `symmetric` banner, a general one whole. Temporary file, then rename.
pub fn write_matrix(comm: &Comm, a: &DistCsr, path: &Path, comment: &str) -> Result<(), IoError> {
    let sym = a.is_symmetric();
    let rank = comm.rank();
    let start = a.row_map().start(rank);
    let mut body = Vec::with_capacity(a.local_nnz() * 28);
    let mut row: Vec<(usize, f64)> = Vec::new();
    let mut count = 0u64;
    for i in 0..a.local_nrows() {
        row.clear();
        row.extend(a.row(i).filter(|&(j, _)| !sym || j <= start + i));
        row.sort_unstable_by_key(|e| e.0);
        for &(j, v) in &row {
            writeln!(body, "{} {} {:e}", start + i + 1, j + 1, v).expect("writing to memory");
            count += 1;
        }
    }
    let total = comm.allreduce(count, ReduceOp::Sum);
    // removed on failure or on a signal; renamed onto `path` on success
    let tmp = crate::paths::shared_temp(comm, path);
    let tmp = tmp.path();
    let mut result: Result<(), IoError> = Ok(());
    for r in 0..comm.size() {
        if r == rank {
            result = (|| {
                let f = if r == 0 { File::create(tmp) } else { std::fs::OpenOptions::new().append(true).open(tmp) }
                    .map_err(|e| ioe(tmp, e))?;
                let mut w = BufWriter::new(f);
                if r == 0 {
                    writeln!(w, "%%MatrixMarket matrix coordinate real {}", if sym { "symmetric" } else { "general" })
                        .map_err(|e| ioe(tmp, e))?;
                    for c in comment.lines() {
                        writeln!(w, "% {c}").map_err(|e| ioe(tmp, e))?;
                    }
                    writeln!(w, "{} {} {}", a.nrows(), a.ncols(), total).map_err(|e| ioe(tmp, e))?;
                }
                w.write_all(&body).map_err(|e| ioe(tmp, e))?;
                w.flush().map_err(|e| ioe(tmp, e))
            })();
        }
        if !comm.all_ok(result.is_ok()) {
            result?;
            return Err(IoError::Invalid(format!("{}: another rank failed to write", path.display())));
        }
    }
    if comm.is_root() {
        result = std::fs::rename(tmp, path).map_err(|e| ioe(path, e));
    }
    if !comm.all_ok(result.is_ok()) {
        result?;
        return Err(IoError::Invalid(format!("{}: rank 0 failed to rename", path.display())));
    }
    Ok(())
}
