//! Generates the table of embedded assets from the files under `assets/`, so that adding a file to the
//! console needs no edit in Rust and no file can be forgotten. Every file becomes one
//! `include_bytes!` entry with its ETag (the first 16 bytes of its SHA-256, hex); nothing is read at
//! run time.

use sha2::{Digest, Sha256};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn collect(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            collect(&path, out)?;
        } else {
            out.push(path);
        }
    }
    Ok(())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let manifest = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR")?);
    let assets = manifest.join("assets");
    println!("cargo:rerun-if-changed={}", assets.display());
    let mut files = Vec::new();
    collect(&assets, &mut files)?;
    files.sort();
    let mut table = String::from("/// Every embedded file: (path relative to assets/, contents, ETag).\npub(crate) static FILES: &[(&str, &[u8], &str)] = &[\n");
    for file in &files {
        // Directories are watched too, so that a new or changed file reruns this script.
        if let Some(parent) = file.parent() {
            println!("cargo:rerun-if-changed={}", parent.display());
        }
        println!("cargo:rerun-if-changed={}", file.display());
        let rel = file
            .strip_prefix(&assets)?
            .to_string_lossy()
            .replace('\\', "/");
        let digest = Sha256::digest(std::fs::read(file)?);
        let etag: String = digest[..16].iter().map(|b| format!("{b:02x}")).collect();
        writeln!(
            table,
            "    ({rel:?}, include_bytes!({:?}), \"\\\"{etag}\\\"\"),",
            file.display().to_string()
        )?;
    }
    table.push_str("];\n");
    let out = PathBuf::from(std::env::var("OUT_DIR")?).join("assets.rs");
    std::fs::write(out, table)?;
    Ok(())
}
