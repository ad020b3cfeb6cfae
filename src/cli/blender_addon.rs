//! `unblock blender-addon`: writes the Blender add-on (`integrations/blender/unblock_blender/`,
//! compiled into this binary) as one zip that Blender 3.4 … 5.x installs from disk, so an
//! installed `unblock` always hands out the add-on of its own version.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

/// The add-on's package folder inside the zip: Blender's legacy installer unpacks it into its
/// add-ons folder, and 4.2+ reads the extension manifest from it.
const PACKAGE: &str = "unblock_blender";

/// Every file of the package, by its name in the package folder.
const FILES: &[(&str, &str)] = &[
    ("__init__.py", include_str!("../../integrations/blender/unblock_blender/__init__.py")),
    ("blender_manifest.toml", include_str!("../../integrations/blender/unblock_blender/blender_manifest.toml")),
    ("actions.py", include_str!("../../integrations/blender/unblock_blender/actions.py")),
    ("bvh.py", include_str!("../../integrations/blender/unblock_blender/bvh.py")),
    ("handlers.py", include_str!("../../integrations/blender/unblock_blender/handlers.py")),
    ("loop.py", include_str!("../../integrations/blender/unblock_blender/loop.py")),
    ("ops.py", include_str!("../../integrations/blender/unblock_blender/ops.py")),
    ("settings.py", include_str!("../../integrations/blender/unblock_blender/settings.py")),
    ("shot.py", include_str!("../../integrations/blender/unblock_blender/shot.py")),
    ("status.py", include_str!("../../integrations/blender/unblock_blender/status.py")),
    ("ui.py", include_str!("../../integrations/blender/unblock_blender/ui.py")),
];

/// Write the Blender add-on zip (install it with Edit → Preferences → Add-ons → Install from Disk).
#[derive(clap::Args)]
pub struct BlenderAddonArgs {
    #[arg(long, default_value = "unblock_blender.zip")]
    pub out: PathBuf,
}

pub fn run(a: &BlenderAddonArgs) -> Result<()> {
    unblock::atomic::write_with(&a.out, |tmp| {
        let file = std::fs::File::create(tmp)?;
        write_zip(file)?;
        Ok(())
    })?;
    println!(
        "wrote {} (unblock add-on {}, {} files): in Blender, Edit > Preferences > Add-ons > Install from Disk",
        a.out.display(),
        env!("CARGO_PKG_VERSION"),
        FILES.len()
    );
    Ok(())
}

/// Stored (uncompressed) entries with a fixed date, so the same build writes the same bytes.
fn write_zip(file: std::fs::File) -> Result<()> {
    let options = SimpleFileOptions::default()
        .compression_method(CompressionMethod::Stored)
        .last_modified_time(DateTime::DEFAULT)
        .unix_permissions(0o644);
    let mut zip = ZipWriter::new(file);
    for (name, text) in FILES {
        let path = format!("{PACKAGE}/{name}");
        zip.start_file(path.as_str(), options).with_context(|| format!("adding {path}"))?;
        zip.write_all(text.as_bytes()).with_context(|| format!("adding {path}"))?;
    }
    zip.finish().context("finishing the zip")?;
    Ok(())
}
