//! Any bytes into the interchange parser: every line is a record or an error that names its
//! line, never a panic; every record it keeps writes back to a line it parses again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarmloc::model::format::{parse_bytes, to_line};

fuzz_target!(|data: &[u8]| {
    let parsed = parse_bytes("fuzz.jsonl", data);
    let lines = data.split(|&b| b == b'\n').count();
    assert!(parsed.errors.iter().all(|e| e.line >= 1 && e.line <= lines));
    for (_, r) in &parsed.records {
        let line = to_line(r);
        let again = parse_bytes("again.jsonl", line.as_bytes());
        assert!(again.errors.is_empty(), "{line}: {:?}", again.errors);
        assert_eq!(again.records.len(), 1, "{line}");
    }
});
