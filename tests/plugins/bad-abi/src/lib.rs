//! A plugin declaring ABI version 999: the host must refuse it without calling anything.
#![allow(unsafe_code)]

use sot_core::plugin::{PluginDeclaration, PluginRegistrar};

/// Must never be called: the host checks the ABI version first.
///
/// # Safety
/// Never called.
pub unsafe extern "C" fn register(_: *mut PluginRegistrar) -> i32 {
    std::process::abort()
}

/// The declaration, with a future ABI version.
#[unsafe(no_mangle)]
pub static SOT_PLUGIN_DECLARATION: PluginDeclaration = PluginDeclaration {
    abi_version: 999,
    rustc_version: c"rustc 0.0.0".as_ptr(),
    core_version: c"0.0.0".as_ptr(),
    register: Some(register),
};
