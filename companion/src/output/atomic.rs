//! Whole files or none: what a run leaves behind (report.json, the SVGs, plan.json, a
//! campaign's table) is written beside its final name and renamed over it, so a reader
//! (the live page, a script polling the run folder, `companion report`) never sees half a
//! file, and a run killed mid-write keeps the previous version rather than a torn one.

use std::io::Write;
use std::path::Path;

/// Writes `contents` to `path` through a temporary file in the same folder (a rename
/// within one file system is atomic on POSIX), flushed to disk before the rename.
pub fn write(path: &Path, contents: impl AsRef<[u8]>) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let mut tmp = tempfile::Builder::new()
        .prefix(".subsweep-")
        .suffix(".part")
        .tempfile_in(dir)?;
    tmp.write_all(contents.as_ref())?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn replaces_the_whole_file_and_leaves_no_part_file_behind() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("report.json");
        std::fs::write(&p, "old, and longer than the new one").unwrap();
        write(&p, "new").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().into_string().unwrap())
            .collect();
        assert_eq!(names, ["report.json"]);
    }

    #[test]
    fn a_missing_folder_is_an_error_naming_nothing_written() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("no-such-folder").join("report.json");
        assert!(write(&p, "x").is_err());
        assert!(!p.exists());
    }
}
