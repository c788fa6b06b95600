//! Suite `fuzz`: mutation fuzzing of every parser of femor's inputs
//! ([`femor_tests::fuzz`]): 100 000 cases per parser (300 in `--quick`), with the counts of
//! accepted and refused inputs, panics, refusals that do not name the file, and the slowest
//! case. A panic or an unnamed refusal fails the suite (after the table is printed).

use anyhow::{bail, Result};
use serde_json::{json, Value};
use std::time::Duration;

pub fn drive(quick: bool, _reps: usize) -> Result<(Value, String)> {
    let cases = if quick { 300 } else { 100_000 };
    let dir = std::env::temp_dir().join(format!("femor-bench-fuzz-{}", std::process::id()));
    let targets = femor_tests::fuzz::targets::all(&dir).map_err(anyhow::Error::msg)?;
    // a panic is counted (and its input kept), not printed once per case
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mut rows = vec![];
    let mut md = format!(
        "{} parsers, {cases} cases each (the valid seeds first, then mutants: byte flips, inserts, deletions, copied stretches, \
         format tokens, truncation; model files: one dataset element, attribute or length changed, a dataset removed, or the file \
         cut short), seed 1, time limit 30 s per case. Every case must give a value or an error that names the file.\n\n\
         | parser | cases | accepted | rejected | panics | errors without the file | slowest case | time |\n|---|---:|---:|---:|---:|---:|---:|---:|\n",
        targets.len()
    );
    let mut failures = vec![];
    for t in &targets {
        eprintln!("femor bench fuzz: {} ({cases} cases)", t.name);
        let r = femor_tests::fuzz::run(t, cases, 1, Duration::from_secs(30));
        md.push_str(&r.row());
        md.push('\n');
        if r.panic_count > 0 || r.unnamed_count > 0 {
            failures.push(format!(
                "{}: {} panics (e.g. {:?}), {} errors without the file (e.g. {:?})",
                r.name,
                r.panic_count,
                r.panics.first().map(|p| String::from_utf8_lossy(p).into_owned()),
                r.unnamed_count,
                r.unnamed.first()
            ));
        }
        rows.push(json!({"parser": r.name, "cases": r.cases, "accepted": r.accepted, "rejected": r.rejected,
            "panics": r.panic_count, "unnamed_errors": r.unnamed_count, "slowest_s": r.slowest.as_secs_f64(),
            "time_s": r.total.as_secs_f64()}));
    }
    std::panic::set_hook(hook);
    let _ = std::fs::remove_dir_all(&dir);
    if !failures.is_empty() {
        eprintln!("{md}");
        bail!("fuzzing found defects:\n{}", failures.join("\n"));
    }
    Ok((json!({"cases_per_parser": cases, "parsers": rows}), md))
}
