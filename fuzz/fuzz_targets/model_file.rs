//! Fuzz target: the saved model file (`hapticell mesh --out`).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    hapticell_fuzz::model_file(data);
});
