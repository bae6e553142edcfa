//! `sotbt replay`: a recording (`--mcap`) as one self-contained HTML page.

use crate::*;

/// The arguments of `sotbt replay`.
#[derive(clap::Args)]
pub(crate) struct ReplayArgs {
    /// The recording (`sotbt run --mcap FILE`, or a killed run's partial file).
    file: std::path::PathBuf,
    /// Where to write the page.
    #[arg(long, value_name = "OUT.html")]
    html: std::path::PathBuf,
    /// Keep at most about N samples in the page (every k-th beyond that; BT transitions and
    /// camera frames are all kept): a page is about 1.8 kB per sample. 30000 is 5 minutes
    /// at 100 Hz.
    #[arg(long, value_name = "N", default_value_t = 30_000)]
    max_samples: usize,
}

/// `sotbt replay`.
pub(crate) fn command(a: ReplayArgs) -> Result<u8, String> {
    use bt_sot_bridge::mcap_log::replay;
    let bytes = std::fs::read(&a.file).map_err(|e| format!("{}: {e}", a.file.display()))?;
    if a.max_samples == 0 {
        return Err("--max-samples 0: the page needs one sample at least".into());
    }
    let data = replay::read_at_most(&bytes, a.max_samples)
        .map_err(|e| format!("{}: {e}", a.file.display()))?;
    let title = a.file.file_name().map_or_else(
        || a.file.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let page = replay::html(&data, &title);
    std::fs::write(&a.html, page).map_err(|e| format!("{}: {e}", a.html.display()))?;
    if let Some(cut) = &data.truncated {
        warn!(
            "sotbt: {}: the file ends early ({cut}); the page shows what came before",
            a.file.display()
        );
    }
    if data.stride > 1 {
        say!(
            "the page shows every {}th of the recording's samples (--max-samples {})",
            data.stride,
            a.max_samples
        );
    }
    say!(
        "wrote {} ({} samples, open it in a browser: no server needed)",
        a.html.display(),
        data.samples
    );
    Ok(code::SUCCESS)
}
