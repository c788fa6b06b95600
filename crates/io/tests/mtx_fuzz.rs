//! Fuzzing the Matrix Market reader: random bytes and random mutations of valid files
//! must give a matrix or a typed error, never a panic. Inputs that once broke the reader
//! live in `tests/fuzz-corpus/` and are replayed here as regression tests.

use std::path::PathBuf;

use femor_distmat::Comm;
use femor_io::mtx::{read_matrix, Triangle};
use proptest::prelude::*;

fn try_bytes(bytes: &[u8], tag: &str) -> Result<(), String> {
    let dir = std::env::temp_dir().join(format!("femor-fuzz-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join("f.mtx");
    std::fs::write(&p, bytes).unwrap();
    let r = std::panic::catch_unwind(|| read_matrix(&Comm::single(), &p, Triangle::Both).map(|_| ()));
    std::fs::remove_dir_all(&dir).ok();
    match r {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => {
            let msg = e.to_string();
            // every error names the file
            if msg.contains("f.mtx") {
                Ok(())
            } else {
                Err(format!("error without the file name: {msg}"))
            }
        }
        Err(_) => Err(format!("panic on input {:?}", String::from_utf8_lossy(bytes))),
    }
}

const VALID: &str =
    "%%MatrixMarket matrix coordinate real symmetric\n% comment\n4 4 5\n1 1 4.0\n2 1 -1.0\n2 2 4.0\n3 3 2.5e0\n4 3 -1\n";

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in prop::collection::vec(any::<u8>(), 0..200)) {
        let mut b = b"%%MatrixMarket matrix coordinate real general\n".to_vec();
        b.extend(bytes);
        prop_assert!(try_bytes(&b, "rand").is_ok(), "{:?}", try_bytes(&b, "rand"));
    }

    #[test]
    fn mutated_valid_files_never_panic(pos in 0usize..VALID.len(), byte in any::<u8>(), cut in 0usize..VALID.len()) {
        let mut b = VALID.as_bytes().to_vec();
        b[pos] = byte;
        b.truncate(cut.max(pos + 1));
        prop_assert!(try_bytes(&b, "mut").is_ok(), "{:?}", try_bytes(&b, "mut"));
    }
}

#[test]
fn corpus_regressions() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz-corpus");
    let mut n = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        let bytes = std::fs::read(&p).unwrap();
        try_bytes(&bytes, "corpus").unwrap_or_else(|m| panic!("{}: {m}", p.display()));
        n += 1;
    }
    assert!(n > 0, "the corpus is empty");
}
