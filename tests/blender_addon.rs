//! `unblock blender-addon`: the zip holds exactly the add-on package of this checkout, at this
//! crate's version, and the add-on's copy of the sidecar's defaults and method names matches the
//! library. (The add-on itself is tested inside Blender: integrations/blender/tests/test_addon.py.)

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::Command;

use unblock::detail::sidecar::Tolerance;
use unblock::model::method::Method;

fn package_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("integrations/blender/unblock_blender")
}

/// Runs `unblock blender-addon --out DIR/NAME` and returns the zip's entries, name -> bytes.
fn write_addon(dir: &Path, name: &str) -> (PathBuf, BTreeMap<String, Vec<u8>>) {
    let out = dir.join(name);
    let run =
        Command::new(env!("CARGO_BIN_EXE_unblock")).args(["blender-addon", "--out"]).arg(&out).output().expect("the unblock binary runs");
    assert!(run.status.success(), "blender-addon failed: {}", String::from_utf8_lossy(&run.stderr));
    let mut archive = zip::ZipArchive::new(std::fs::File::open(&out).unwrap()).expect("a valid zip");
    let mut entries = BTreeMap::new();
    for i in 0..archive.len() {
        let mut entry = archive.by_index(i).unwrap();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).unwrap();
        entries.insert(entry.name().expect("a UTF-8 entry name").to_string(), bytes);
    }
    (out, entries)
}

fn text<'a>(entries: &'a BTreeMap<String, Vec<u8>>, file: &str) -> &'a str {
    std::str::from_utf8(&entries[&format!("unblock_blender/{file}")]).unwrap()
}

#[test]
fn the_zip_holds_the_package_folder_as_it_is_in_the_checkout() {
    let dir = tempfile::tempdir().unwrap();
    let (out, entries) = write_addon(dir.path(), "unblock_blender.zip");
    let mut on_disk = BTreeMap::new();
    for file in std::fs::read_dir(package_dir()).unwrap() {
        let file = file.unwrap();
        if file.file_type().unwrap().is_file() {
            let name = file.file_name().into_string().unwrap();
            on_disk.insert(format!("unblock_blender/{name}"), std::fs::read(file.path()).unwrap());
        }
    }
    assert_eq!(
        entries.keys().collect::<Vec<_>>(),
        on_disk.keys().collect::<Vec<_>>(),
        "a package file is missing from src/cli/blender_addon.rs's list"
    );
    assert!(entries == on_disk, "the zip's files differ from the package folder's");
    // Written atomically (no temporary left beside it) and the same bytes every time.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    let (again, _) = write_addon(dir.path(), "again.zip");
    assert_eq!(std::fs::read(out).unwrap(), std::fs::read(again).unwrap());
}

#[test]
fn the_manifest_and_bl_info_carry_this_crates_version() {
    let dir = tempfile::tempdir().unwrap();
    let (_, entries) = write_addon(dir.path(), "a.zip");
    let manifest: toml::Table = text(&entries, "blender_manifest.toml").parse().expect("the manifest is TOML");
    assert_eq!(manifest["version"].as_str(), Some(env!("CARGO_PKG_VERSION")));
    assert_eq!(manifest["id"].as_str(), Some("unblock_blender"), "the extension id is the package folder's name");
    assert_eq!(manifest["type"].as_str(), Some("add-on"));
    assert!(manifest["permissions"].as_table().is_some_and(|p| p.contains_key("files")), "permissions.files is stated");

    let version: Vec<&str> = env!("CARGO_PKG_VERSION").split('.').collect();
    let bl_info_version = format!("\"version\": ({}),", version.join(", "));
    assert!(text(&entries, "__init__.py").contains(&bl_info_version), "bl_info lacks {bl_info_version}");
}

/// The value of `NAME = VALUE` in a Python module.
fn python_constant<'a>(module: &'a str, name: &str) -> &'a str {
    let prefix = format!("{name} = ");
    module.lines().find_map(|l| l.strip_prefix(&prefix)).unwrap_or_else(|| panic!("{name} not found"))
}

#[test]
fn the_addons_sidecar_defaults_and_methods_are_the_librarys() {
    let shot = std::fs::read_to_string(package_dir().join("shot.py")).unwrap();
    let defaults = Tolerance::default();
    assert_eq!(python_constant(&shot, "DEFAULT_TOLERANCE_POSED").parse::<f32>().unwrap(), defaults.posed);
    assert_eq!(python_constant(&shot, "DEFAULT_TOLERANCE_UNPOSED").parse::<f32>().unwrap(), defaults.unposed);
    let names: Vec<String> = Method::ALL.iter().map(|m| format!("\"{}\"", m.name())).collect();
    assert_eq!(python_constant(&shot, "METHODS"), format!("({})", names.join(", ")));
}
