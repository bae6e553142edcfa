//! A plugin of the right ABI version whose version strings are NULL: the host must refuse it
//! (reading them would be a SIGSEGV), without calling anything.
#![allow(unsafe_code)]

use sot_core::plugin::{PluginDeclaration, PluginRegistrar};

/// Must never be called: the host checks the declaration first.
///
/// # Safety
/// Never called.
pub unsafe extern "C" fn register(_: *mut PluginRegistrar) -> i32 {
    std::process::abort()
}

/// The declaration, with NULL strings.
#[unsafe(no_mangle)]
pub static SOT_PLUGIN_DECLARATION: PluginDeclaration = PluginDeclaration {
    abi_version: sot_core::plugin::ABI_VERSION,
    rustc_version: std::ptr::null(),
    core_version: std::ptr::null(),
    register: Some(register),
};
