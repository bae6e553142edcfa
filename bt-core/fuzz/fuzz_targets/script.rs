//! Fuzzes the script parser and evaluator.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(src) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(script) = bt_core::script::Script::parse(src) {
        let mut bbs = bt_core::Blackboards::default();
        let bb = bbs.add("Main", None, false);
        let _ = script.eval(&mut bbs, bb);
    }
});
