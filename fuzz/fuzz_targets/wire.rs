//! Any bytes into the wire decoder (header, bincode body, every validation rule): it returns a
//! message or an error, never panics; a message it accepts encodes back to bytes it accepts
//! again, equal.
#![no_main]

use libfuzzer_sys::fuzz_target;
use swarmloc::protocol::wire::{decode, encode, WireStats};

fuzz_target!(|data: &[u8]| {
    let mut stats = WireStats::default();
    if let Some(m) = stats.accept("swarmloc/f/meas/n", data) {
        let again = encode(&m);
        let (back, _) = decode(&again).expect("a message the decoder accepted decodes again");
        // NaN-free by validation, so equality is meaningful
        assert_eq!(back, m);
    }
});
