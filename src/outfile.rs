//! Every file the program writes goes through here, so three guarantees hold everywhere:
//! - an output is checked before any work starts: its folder exists and takes files, and it
//!   is none of the run's inputs (`eval --out` given the weights file is refused, not appended to);
//! - a single-file output appears complete or not at all: it is written to a temporary beside
//!   it (`.NAME.partial`), fsync'd and renamed over the target; a failed or refused write
//!   removes the temporary, and the temporary of a killed run is reused by the next writer;
//! - a file that must have one writer at a time (a results file) is held by an advisory lock
//!   (`flock` on `.NAME.lock`, released by the kernel when the holder dies, so it never goes
//!   stale); a second writer is told the holder's pid and stops.
use crate::{Error, Result};
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// FNV-1a over 8-byte words (then the tail): cheap, stable across platforms and Rust versions,
/// enough to catch flipped or zeroed bytes.
pub fn checksum(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut words = bytes.chunks_exact(8);
    for w in &mut words {
        h ^= u64::from_le_bytes(w.try_into().unwrap());
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    for b in words.remainder() {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// The longest file name most filesystems take (ext4, xfs, btrfs, tmpfs: 255 bytes).
const NAME_MAX: usize = 255;

/// `.NAME.SUFFIX` beside `path`. A name so long that this would pass the file system's limit
/// (a legal 250-byte output name) is shortened to a prefix and a hash of the whole name
/// (`.PREFIX~HASH.SUFFIX`), so a file the user may create never fails for its helper's name.
fn sibling(path: &Path, suffix: &str) -> Result<PathBuf> {
    let name = path.file_name().ok_or_else(|| Error::input(format!("output path {} has no file name", path.display())))?;
    let name = name.to_string_lossy();
    let full = format!(".{name}.{suffix}");
    if full.len() <= NAME_MAX {
        return Ok(path.with_file_name(full));
    }
    let hash = format!("{:016x}", checksum(name.as_bytes()));
    let mut keep = NAME_MAX - (hash.len() + suffix.len() + 3);
    while !name.is_char_boundary(keep) {
        keep -= 1;
    }
    Ok(path.with_file_name(format!(".{}~{hash}.{suffix}", &name[..keep])))
}

/// An error writing `path` through its temporary `tmp`: named by the user's file.
fn write_err(path: &Path, tmp: &Path, e: std::io::Error) -> Error {
    let name = tmp.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    Error::io(path, std::io::Error::new(e.kind(), format!("{e} (writing its temporary {name}; nothing was replaced)")))
}

/// Whether two paths name the same existing file (or folder).
fn same_file(a: &Path, b: &Path) -> bool {
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        #[cfg(unix)]
        (Ok(x), Ok(y)) => {
            use std::os::unix::fs::MetadataExt;
            x.dev() == y.dev() && x.ino() == y.ino()
        }
        #[cfg(not(unix))]
        (Ok(_), Ok(_)) => matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y),
        _ => false,
    }
}

/// The folder an output goes into ("." for a bare file name).
fn folder_of(path: &Path) -> &Path {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    }
}

/// Checks `folder` exists and takes new files (a probe file is created and removed: permission
/// bits do not tell, e.g. for root or a read-only mount).
pub fn check_folder(folder: &Path) -> Result<()> {
    let meta = std::fs::metadata(folder).map_err(|e| Error::input(format!("output folder {} cannot be used: {e}", folder.display())))?;
    if !meta.is_dir() {
        return Err(Error::input(format!("output folder {} is not a folder", folder.display())));
    }
    let probe = folder.join(format!(".hilewm-probe-{}", std::process::id()));
    OpenOptions::new().write(true).create(true).truncate(true).open(&probe).map_err(|e| Error::input(format!("output folder {} does not take new files: {e}", folder.display())))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// An output is none of the run's inputs (`(what, path)`, e.g. `("weights file", p)`) and does
/// not lie inside an input folder.
pub fn check_not_input(out: &Path, inputs: &[(&str, &Path)]) -> Result<()> {
    for (what, inp) in inputs {
        if same_file(out, inp) {
            return Err(Error::input(format!("output {} is the {what} {} this run reads: refusing to write over an input", out.display(), inp.display())));
        }
        if inp.is_dir() {
            if let (Ok(dir), Ok(parent)) = (inp.canonicalize(), folder_of(out).canonicalize()) {
                if parent.starts_with(&dir) {
                    return Err(Error::input(format!("output {} lies inside the {what} {} this run reads: write it elsewhere", out.display(), inp.display())));
                }
            }
        }
    }
    Ok(())
}

/// Checks a single-file output before any work: not a folder, its folder takes files, and it
/// is none of `inputs`.
pub fn check_output(out: &Path, inputs: &[(&str, &Path)]) -> Result<()> {
    if out.is_dir() {
        return Err(Error::input(format!("output {} is a folder; give a file name", out.display())));
    }
    sibling(out, "partial")?;
    check_folder(folder_of(out))?;
    check_not_input(out, inputs)
}

/// Opens (creating) `path` and takes its exclusive advisory lock without waiting. `Ok(None)`
/// when another process holds it. After locking, the path is checked to still name the locked
/// file: a holder that renamed or removed it (an [`AtomicFile`] commit) leaves an orphan lock,
/// and the open is retried.
fn open_locked(path: &Path) -> Result<Option<File>> {
    let io = |e| Error::io(path, e);
    loop {
        let f = OpenOptions::new().read(true).write(true).create(true).truncate(false).open(path).map_err(io)?;
        match f.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => return Ok(None),
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        #[cfg(unix)]
        {
            use std::os::unix::fs::MetadataExt;
            let held = f.metadata().map_err(io)?;
            match std::fs::metadata(path) {
                Ok(now) if now.dev() == held.dev() && now.ino() == held.ino() => return Ok(Some(f)),
                _ => continue,
            }
        }
        #[cfg(not(unix))]
        return Ok(Some(f));
    }
}

/// A single-file output being written. Bytes go to `.NAME.partial` beside the target;
/// [`commit`](Self::commit) fsyncs and renames it over the target. Dropped without a commit
/// (an error on the way), the temporary is removed, so a failed write leaves nothing behind.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    file: Option<std::io::BufWriter<File>>,
}

impl AtomicFile {
    /// Starts writing `path`. The temporary is locked while it is written: a second writer of
    /// the same output is refused; a temporary left by a killed run is unlocked and reused.
    pub fn create(path: &Path) -> Result<Self> {
        let tmp = sibling(path, "partial")?;
        let f = open_locked(&tmp)
            .map_err(|e| match e {
                Error::Io { source, .. } => write_err(path, &tmp, source),
                e => e,
            })?
            .ok_or_else(|| Error::input(format!("{} is being written by another process (its temporary {} is locked)", path.display(), tmp.display())))?;
        f.set_len(0).map_err(|e| write_err(path, &tmp, e))?;
        Ok(AtomicFile { path: path.into(), tmp, file: Some(std::io::BufWriter::new(f)) })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Makes the written bytes the target file, durably: the buffered bytes are flushed and
    /// fsync'd while the temporary is still this writer's, so a failure there (a full disk)
    /// removes the temporary (on drop) and names the user's file; only then is it renamed.
    pub fn commit(mut self) -> Result<()> {
        let w = self.file.as_mut().expect("not committed yet");
        w.flush().map_err(|e| write_err(&self.path, &self.tmp, e))?;
        w.get_ref().sync_all().map_err(|e| write_err(&self.path, &self.tmp, e))?;
        if let Err(e) = std::fs::rename(&self.tmp, &self.path) {
            return Err(write_err(&self.path, &self.tmp, e));
        }
        // Renamed: nothing is left for drop to remove.
        self.file = None;
        // The new directory entry, durable too (best effort: not every filesystem allows it).
        if let Ok(d) = File::open(folder_of(&self.path)) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.file.as_mut().expect("not committed yet").write(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.file.as_mut().expect("not committed yet").flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.file.take().is_some() {
            // Still locked here, so no other writer has reused it.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` so that readers see either the old file or the complete new one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes).map_err(|e| write_err(path, &f.tmp, e))?;
    f.commit()
}

/// The lock file of `path` that [`WriterLock`] holds (`.NAME.lock`, shortened like every
/// helper's name).
pub fn lock_path(path: &Path) -> Result<PathBuf> {
    sibling(path, "lock")
}

/// The advisory lock of one writer on `path` (a results file): `.NAME.lock` beside it, holding
/// the holder's pid. Released when dropped or when the process dies.
pub struct WriterLock {
    path: PathBuf,
    lock: PathBuf,
    _file: File,
}

impl WriterLock {
    /// Takes the lock of `path`, or says which process holds it.
    pub fn acquire(path: &Path) -> Result<Self> {
        let lock = lock_path(path)?;
        let Some(mut f) = open_locked(&lock)? else {
            let mut holder = String::new();
            let _ = File::open(&lock).and_then(|mut f| f.read_to_string(&mut holder));
            let holder = holder.trim();
            let who = if holder.is_empty() { "another process".to_string() } else { format!("process {holder}") };
            return Err(Error::input(format!("{} is in use: {who} holds its lock {} (one writer at a time; wait for it or use another output)", path.display(), lock.display())));
        };
        let io = |e| Error::io(&lock, e);
        f.set_len(0).map_err(io)?;
        f.rewind().map_err(io)?;
        writeln!(f, "{}", std::process::id()).map_err(io)?;
        Ok(WriterLock { path: path.into(), lock, _file: f })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl Drop for WriterLock {
    fn drop(&mut self) {
        // Removed while still held; a process that opened it meanwhile sees the path gone
        // after locking and opens afresh (see `open_locked`).
        let _ = std::fs::remove_file(&self.lock);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hilewm-outfile-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn names(d: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
        v.sort();
        v
    }

    #[test]
    fn a_dropped_write_leaves_no_file_and_a_commit_replaces_the_target() {
        let d = dir("atomic");
        let p = d.join("out.bin");
        std::fs::write(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(names(&d), vec!["out.bin"]);
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
        assert_eq!(names(&d), vec!["out.bin"]);
    }

    #[test]
    fn a_killed_runs_temporary_is_reused_and_a_live_one_refused() {
        let d = dir("stale");
        let p = d.join("out.bin");
        std::fs::write(d.join(".out.bin.partial"), b"stale bytes of a killed run").unwrap();
        write_atomic(&p, b"x").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"x");
        assert_eq!(names(&d), vec!["out.bin"]);
        let _busy = AtomicFile::create(&p).unwrap();
        let e = AtomicFile::create(&p).err().unwrap().to_string();
        assert!(e.contains("being written by another process"), "{e}");
    }

    #[test]
    fn helper_names_of_a_250_byte_name_stay_within_the_limit() {
        let d = dir("long");
        let name = format!("{}.bin", "x".repeat(246));
        assert_eq!(name.len(), 250);
        let p = d.join(&name);
        for suffix in ["partial", "lock"] {
            let s = sibling(&p, suffix).unwrap();
            let n = s.file_name().unwrap().to_string_lossy().into_owned();
            assert!(n.len() <= NAME_MAX && n.starts_with(".xxx") && n.ends_with(&format!(".{suffix}")), "{n}");
            assert_eq!(sibling(&p, suffix).unwrap(), s, "the same name every time (a killed run's is reused)");
        }
        assert_eq!(sibling(&d.join("short.bin"), "partial").unwrap(), d.join(".short.bin.partial"));
        write_atomic(&p, b"x").unwrap();
        let _lock = WriterLock::acquire(&p).unwrap();
        assert_eq!(names(&d).len(), 2);
    }

    #[test]
    fn a_second_writer_lock_names_the_holder() {
        let d = dir("lock");
        let p = d.join("results.jsonl");
        let held = WriterLock::acquire(&p).unwrap();
        let e = WriterLock::acquire(&p).err().unwrap().to_string();
        assert!(e.contains(&format!("process {}", std::process::id())), "{e}");
        drop(held);
        assert_eq!(names(&d), Vec::<String>::new());
        let _again = WriterLock::acquire(&p).unwrap();
    }

    #[test]
    fn outputs_that_are_inputs_or_in_missing_folders_are_refused() {
        let d = dir("check");
        let w = d.join("model.safetensors");
        std::fs::write(&w, b"weights").unwrap();
        let e = check_output(&w, &[("weights file", &w)]).unwrap_err().to_string();
        assert!(e.contains("is the weights file") && e.contains("refusing"), "{e}");
        // The same file under another spelling.
        let other = d.join(".").join("model.safetensors");
        assert!(check_output(&other, &[("weights file", &w)]).is_err());
        let e = check_output(&d.join("no-such-folder").join("r.jsonl"), &[]).unwrap_err().to_string();
        assert!(e.contains("no-such-folder") && e.contains("cannot be used"), "{e}");
        let e = check_output(&d, &[]).unwrap_err().to_string();
        assert!(e.contains("is a folder"), "{e}");
        let e = check_output(&d.join("inside.jsonl"), &[("dataset", &d)]).unwrap_err().to_string();
        assert!(e.contains("inside the dataset"), "{e}");
        check_output(&d.join("fresh.jsonl"), &[("weights file", &w)]).unwrap();
        assert_eq!(names(&d), vec!["model.safetensors"]);
    }
}

/// Refuses an output whose name does not end in `.ext` (`what` writes that format only).
pub fn require_extension(out: &Path, ext: &str, what: &str) -> Result<()> {
    if !out.extension().is_some_and(|e| e.eq_ignore_ascii_case(ext)) {
        return Err(Error::input(format!("--out {}: {what} writes {} only; give a .{ext} file name", out.display(), ext.to_uppercase())));
    }
    Ok(())
}

/// Writes an RGB picture (`w` x `h`, 3 bytes a pixel) as a PNG, atomically.
/// Writes RGB frames `[h, w, 3]` as a looping GIF at 10 frames per second (the env's rate),
/// encoded in memory (the trailer is written when the encoder drops) and then written whole, so
/// an interrupted write never leaves a truncated GIF. Frames come from an iterator so a long
/// episode is drawn one frame at a time.
pub fn write_gif<F: AsRef<[u8]>>(path: &Path, w: usize, h: usize, frames: impl IntoIterator<Item = Result<F>>) -> Result<()> {
    let gif_err = |e: image::ImageError| Error::Format { path: path.display().to_string(), detail: format!("GIF encoding: {e}") };
    let mut bytes = Vec::new();
    {
        let mut enc = image::codecs::gif::GifEncoder::new_with_speed(&mut bytes, 10);
        enc.set_repeat(image::codecs::gif::Repeat::Infinite).map_err(gif_err)?;
        for rgb in frames {
            let rgb = rgb?;
            let rgb = rgb.as_ref();
            if rgb.len() != w * h * 3 {
                return Err(Error::input(format!("{}: a GIF frame of {} bytes, expected {w} x {h} x 3", path.display(), rgb.len())));
            }
            let img = image::RgbaImage::from_fn(w as u32, h as u32, |x, y| {
                let o = (y as usize * w + x as usize) * 3;
                image::Rgba([rgb[o], rgb[o + 1], rgb[o + 2], 255])
            });
            enc.encode_frame(image::Frame::from_parts(img, 0, 0, image::Delay::from_numer_denom_ms(100, 1))).map_err(gif_err)?;
        }
    }
    write_atomic(path, &bytes)
}

pub fn write_png(path: &Path, rgb: &[u8], w: usize, h: usize) -> Result<()> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| Error::Format { path: path.display().to_string(), detail: format!("encoding a PNG: {e}") })?;
    write_atomic(path, &bytes)
}
