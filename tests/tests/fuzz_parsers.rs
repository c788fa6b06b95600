//! A bounded fuzz run of every parser in `make test` (seconds): mutants of valid inputs
//! give a value or an error naming the file, never a panic or a hang. `make fuzz` runs
//! 100 000 cases per parser.

use std::time::Duration;

#[test]
fn every_parser_survives_its_mutants() {
    let dir = std::env::temp_dir().join(format!("femor-fuzz-test-{}", std::process::id()));
    let targets = femor_tests::fuzz::targets::all(&dir).unwrap();
    assert!(targets.len() >= 18, "{} targets", targets.len());
    let mut failures = vec![];
    for t in &targets {
        let cases = if t.name == "hdf5-model" { 150 } else { 400 };
        let r = femor_tests::fuzz::run(t, cases, 7, Duration::from_secs(60));
        assert_eq!(r.cases, cases);
        // the seeds are valid: at least they are accepted
        assert!(r.accepted >= 1, "{}: not even the seeds were accepted", r.name);
        if r.panic_count > 0 || r.unnamed_count > 0 {
            failures.push(format!(
                "{}: {} panics {:?}; errors without the file: {:?}",
                r.name,
                r.panic_count,
                r.panics.iter().map(|p| String::from_utf8_lossy(p).into_owned()).collect::<Vec<_>>(),
                r.unnamed
            ));
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
