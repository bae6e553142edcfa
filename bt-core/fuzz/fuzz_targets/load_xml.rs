//! Fuzzes loading, instantiating, ticking and halting arbitrary XML.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let mut f = bt_core::Factory::new();
    bt_core::trace::register_test_nodes(&mut f);
    if f.load_text(text).is_ok()
        && let Ok(mut tree) = f.create_tree(None)
    {
        for _ in 0..4 {
            let _ = tree.tick(bt_core::TickMode::Once);
        }
        let _ = tree.halt_tree();
    }
});
