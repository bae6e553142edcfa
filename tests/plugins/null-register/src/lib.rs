//! A plugin whose declaration is right but for a NULL register function: the host must refuse
//! it (calling it would be a SIGSEGV).
#![allow(unsafe_code)]

use sot_core::plugin::PluginDeclaration;

/// The declaration, with no register function.
#[unsafe(no_mangle)]
pub static SOT_PLUGIN_DECLARATION: PluginDeclaration = PluginDeclaration {
    abi_version: sot_core::plugin::ABI_VERSION,
    rustc_version: sot_core::plugin::RUSTC_VERSION.as_ptr().cast(),
    core_version: sot_core::plugin::SOT_CORE_VERSION.as_ptr().cast(),
    register: None,
};
