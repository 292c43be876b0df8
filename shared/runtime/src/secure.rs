//! Security on one host: the deployment's iceoryx2 root folder, its per-deployment prefix, the
//! privacy of its shared-memory files, tamper detection before a node is created, and a bound
//! on node creation (docs/operations.md, "Security on one host").
//!
//! Threat: another local, unprivileged user who can read `/dev/shm` and the temp directory.
//! What iceoryx2 0.10 does (read from its sources and checked by `tests/secure_*.rs`):
//!
//! - files under the root path (static service and node details, node monitors, event sockets,
//!   tags) are created 0400/0600 and their folders 0750: a root folder of mode 0700 owned by the
//!   service user makes all of them unreachable for others;
//! - every `/dev/shm` segment (dynamic service state, connections, data segments) is `fchmod`ed
//!   to 0600 after initialisation, **except** the per-prefix `global_mgmt` segment, which is
//!   `fchmod`ed to 0666 (`enable_global_access(true)`); the umask has no effect on an explicit
//!   `fchmod` and there is no configuration key for it. Anyone who writes 16 bytes into that
//!   segment, or truncates it to 0 bytes, stops (or hangs: iceoryx2 retries a zero-size segment
//!   forever) every later node creation of the prefix.
//!
//! What this module does about it, before every node ([`crate::transport::open_node`], used by every process):
//!
//! 1. [`prepare_root`]: the root is `--iceoryx2-root`, else `$RUNTIME_DIRECTORY` (systemd's
//!    `RuntimeDirectory=`), else `$XDG_RUNTIME_DIR/roadfuse`, else `<temp>/roadfuse-<uid>`
//!    ([`resolve_root`]); it is created 0700; it is refused when it is a symbolic link, not a
//!    folder, owned by another uid, or group/world-writable, or when its parent lets another
//!    user replace it (owned by another user, or writable by others and not sticky); a folder
//!    of ours that others may only read or enter (systemd's default
//!    `RuntimeDirectoryMode=0755`) is tightened to 0700;
//! 2. [`deployment_prefix`]: a prefix with a random part per deployment (`rf<8 hex>_`), stored
//!    in `<root>/prefix` (0600) so that every process of the deployment finds the same one;
//!    `--iceoryx2-prefix` overrides it;
//! 3. [`check_shm`]: any `/dev/shm` file of the prefix owned by another uid, with group/other
//!    permission bits, not a regular file, or readable but empty (the hang) is refused, naming
//!    the file;
//! 4. [`precreate_global_mgmt`]: the `global_mgmt` segment is created by us, 0600, with the
//!    layout iceoryx2 0.10 writes (version word, node counter), before iceoryx2 looks for it;
//!    iceoryx2 then opens it instead of creating a world-writable one. [`restrict_prefix_files`]
//!    afterwards removes group/other bits from any file of the prefix that still has them;
//! 5. the node is created on a helper thread and waited for at most [`NODE_CREATION_BOUND`]: a
//!    creation that does not finish is an error that lists the prefix's files, never a silent
//!    hang.

use std::io::Write;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use iceoryx2::prelude::{Config, SemanticString};
use thiserror::Error;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The name of the file in the root that holds the deployment's prefix.
pub const PREFIX_FILE: &str = "prefix";

/// Longest wait for iceoryx2 to create a node before [`crate::transport::open_node`] gives up.
pub const NODE_CREATION_BOUND: core::time::Duration = core::time::Duration::from_secs(10);

/// The iceoryx2 version whose `global_mgmt` layout [`precreate_global_mgmt`] writes.
pub const ICEORYX2_VERSION: (u16, u16, u16) = (0, 10, 0);

/// SHA-1 of `iceoryx2::node::global_management_segment::State` (the type name iceoryx2 hashes
/// into the segment's file name), hex.
const GLOBAL_MGMT_TYPE_HASH: &str = "9204dd183d1c4d8e1ff592a30766ffa6765aa8b5";

/// A deployment's security set-up was refused or failed.
#[derive(Debug, Error)]
pub enum SecureError {
    /// The root folder is owned by another user.
    #[error(
        "iceoryx2 root {path}: owned by uid {owner}, mode {mode:04o}, but this process runs as uid {uid}: another user created it (a planted folder would let them read or block every roadfuse process). Remove it as root (rm -r {path}) or give roadfuse a root of its own (--iceoryx2-root, systemd RuntimeDirectory=, or $XDG_RUNTIME_DIR)"
    )]
    RootOwner {
        /// The folder.
        path: String,
        /// Its owner.
        owner: u32,
        /// Its permission bits.
        mode: u32,
        /// This process's effective uid.
        uid: u32,
    },
    /// The root folder is group- or world-writable.
    #[error(
        "iceoryx2 root {path}: mode {mode:04o} is group- or world-writable (owner uid {owner}): others may have planted files in it. Remove it (rm -r {path}) and let roadfuse create it with mode 0700, or chmod 0700 it after checking its contents"
    )]
    RootWritable {
        /// The folder.
        path: String,
        /// Its owner.
        owner: u32,
        /// Its permission bits.
        mode: u32,
    },
    /// The root's parent folder lets another user replace the root.
    #[error(
        "iceoryx2 root {path}: its parent folder {parent} (owner uid {owner}, mode {mode:04o}) lets another user rename or replace the root: use a root whose parent is owned by this user or root and is not writable by others (or is sticky, like /tmp)"
    )]
    RootParent {
        /// The root.
        path: String,
        /// Its parent.
        parent: String,
        /// The parent's owner.
        owner: u32,
        /// The parent's permission bits.
        mode: u32,
    },
    /// The root is not a plain folder.
    #[error(
        "iceoryx2 root {path}: is {kind}, not a folder: refusing to use it (remove it, or choose another --iceoryx2-root)"
    )]
    RootNotDir {
        /// The path.
        path: String,
        /// What it is.
        kind: &'static str,
    },
    /// A file of the deployment's prefix in `/dev/shm` was not created by this user as
    /// iceoryx2 creates it.
    #[error(
        "iceoryx2 shared memory {file}: {reason} (owner uid {owner}, mode {mode:04o}, {size} bytes; this process runs as uid {uid}): refusing to start the node on prefix {prefix:?}. Someone tampered with this deployment's shared memory: remove the file as root (rm {file}), find out who created it, or start the deployment with a new prefix (delete {prefix_file} or pass another --iceoryx2-prefix)"
    )]
    Tampered {
        /// The file.
        file: String,
        /// What is wrong with it.
        reason: &'static str,
        /// Its owner.
        owner: u32,
        /// Its permission bits.
        mode: u32,
        /// Its size.
        size: u64,
        /// This process's effective uid.
        uid: u32,
        /// The deployment's prefix.
        prefix: String,
        /// Where the prefix is stored.
        prefix_file: String,
    },
    /// The prefix file or a given prefix is unusable.
    #[error("iceoryx2 prefix {path}: {reason}")]
    Prefix {
        /// The file, or `--iceoryx2-prefix`.
        path: String,
        /// Why.
        reason: String,
    },
    /// Node creation did not finish in time.
    #[error(
        "creating iceoryx2 node {name} on prefix {prefix:?} (root {root}) did not finish within {bound_s} s; files of the prefix in /dev/shm: {files}. A damaged or foreign segment makes iceoryx2 wait: stop the deployment, remove these files, start again"
    )]
    NodeCreationHangs {
        /// The node name.
        name: String,
        /// The prefix.
        prefix: String,
        /// The root.
        root: String,
        /// The bound, s.
        bound_s: u64,
        /// `name (uid, mode, size)` of every file of the prefix.
        files: String,
    },
    /// iceoryx2 refused to create the node (the transport's error, rendered).
    #[error("{0}")]
    Node(String),
    /// A file-system operation failed.
    #[error("{what} {path}: {source}")]
    Io {
        /// The operation.
        what: &'static str,
        /// The path.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
}

pub(crate) fn io<'a>(
    what: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> SecureError + 'a {
    move |source| SecureError::Io {
        what,
        path: path.display().to_string(),
        source,
    }
}

/// This process's effective uid.
pub fn euid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// The deployment root a process uses: `explicit` (`--iceoryx2-root`), else
/// `$RUNTIME_DIRECTORY` (its first entry), else `$XDG_RUNTIME_DIR/roadfuse`, else
/// `<temp>/roadfuse-<uid>`.
pub fn resolve_root(explicit: Option<&Path>) -> PathBuf {
    if let Some(p) = explicit {
        return p.to_path_buf();
    }
    let env = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    if let Some(dirs) = env("RUNTIME_DIRECTORY") {
        // systemd separates several RuntimeDirectory= entries with ':'.
        let first = dirs
            .to_string_lossy()
            .split(':')
            .next()
            .unwrap_or_default()
            .to_owned();
        if !first.is_empty() {
            return PathBuf::from(first);
        }
    }
    if let Some(xdg) = env("XDG_RUNTIME_DIR") {
        return PathBuf::from(xdg).join("roadfuse");
    }
    std::env::temp_dir().join(format!("roadfuse-{}", euid()))
}

/// What [`prepare_root`] found and did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RootState {
    /// The root folder.
    pub path: PathBuf,
    /// Whether this call created it.
    pub created: bool,
    /// The mode it had when it was ours but readable or searchable by others (it is now 0700).
    pub tightened_from: Option<u32>,
}

/// Creates the root folder `root` with mode 0700 if it is missing (its parents with the
/// default mode), and checks it: a symbolic link, a non-folder, a folder owned by another uid
/// or one that is group/world-writable is refused; one of ours that others may only read or
/// enter is tightened to 0700.
pub fn prepare_root(root: &Path) -> Result<RootState, SecureError> {
    let mut created = false;
    if std::fs::symlink_metadata(root).is_err() {
        if let Some(parent) = root.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io("creating", parent))?;
        }
        match std::fs::DirBuilder::new().mode(0o700).create(root) {
            Ok(()) => created = true,
            // Another process of the deployment was faster; it is checked below.
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io("creating", root)(e)),
        }
    }
    let meta = std::fs::symlink_metadata(root).map_err(io("reading", root))?;
    let path = root.display().to_string();
    let ft = meta.file_type();
    if ft.is_symlink() {
        return Err(SecureError::RootNotDir {
            path,
            kind: "a symbolic link",
        });
    }
    if !ft.is_dir() {
        return Err(SecureError::RootNotDir {
            path,
            kind: "not a folder",
        });
    }
    let mode = meta.mode() & 0o7777;
    let uid = euid();
    if meta.uid() != uid {
        return Err(SecureError::RootOwner {
            path,
            owner: meta.uid(),
            mode,
            uid,
        });
    }
    if mode & 0o022 != 0 {
        return Err(SecureError::RootWritable {
            path,
            owner: meta.uid(),
            mode,
        });
    }
    if let Some(parent) = root.parent().filter(|p| !p.as_os_str().is_empty()) {
        let pm = std::fs::metadata(parent).map_err(io("reading", parent))?;
        let (powner, pmode) = (pm.uid(), pm.mode() & 0o7777);
        let foreign = powner != uid && powner != 0;
        let open_to_others = pmode & 0o022 != 0 && pmode & 0o1000 == 0;
        if foreign || open_to_others {
            return Err(SecureError::RootParent {
                path,
                parent: parent.display().to_string(),
                owner: powner,
                mode: pmode,
            });
        }
    }
    let mut tightened_from = None;
    if mode & 0o077 != 0 {
        std::fs::set_permissions(root, std::fs::Permissions::from_mode(0o700))
            .map_err(io("chmod 0700", root))?;
        tightened_from = Some(mode);
    }
    Ok(RootState {
        path: root.to_path_buf(),
        created,
        tightened_from,
    })
}

/// A root for one job inside this user's default root (`<default root>/<tag>`), for an
/// orchestrator such as `roadfuse run` that gives each of its jobs a root of its own: the
/// default root is prepared and checked first ([`prepare_root`]), so the job's root is never
/// in a folder another user controls. The job's root itself is created by its processes.
pub fn job_root(tag: &str) -> Result<PathBuf, SecureError> {
    let base = prepare_root(&resolve_root(None))?;
    Ok(base.path.join(tag))
}

/// Whether `p` can be an iceoryx2 prefix (and a `/dev/shm` file-name start).
pub fn valid_prefix(p: &str) -> bool {
    (1..=32).contains(&p.len())
        && p.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
}

fn random_u32() -> Result<u32, SecureError> {
    let mut buf = [0u8; 4];
    // SAFETY: getrandom writes at most `buf.len()` bytes into `buf`.
    let n = unsafe { libc::getrandom(buf.as_mut_ptr().cast(), buf.len(), 0) };
    if n != buf.len() as isize {
        return Err(SecureError::Prefix {
            path: "getrandom".into(),
            reason: std::io::Error::last_os_error().to_string(),
        });
    }
    Ok(u32::from_ne_bytes(buf))
}

/// The deployment's prefix: `explicit` (`--iceoryx2-prefix`) if given, else the one stored in
/// `<root>/prefix`, else a new `rf<8 random hex>_` stored there with mode 0600 (atomically: of
/// processes starting at once, every one ends up with the first one's).
pub fn deployment_prefix(root: &Path, explicit: Option<&str>) -> Result<String, SecureError> {
    if let Some(p) = explicit {
        if !valid_prefix(p) {
            return Err(SecureError::Prefix {
                path: "--iceoryx2-prefix".into(),
                reason: format!("{p:?}: a prefix is 1 to 32 characters of [A-Za-z0-9_-]"),
            });
        }
        return Ok(p.to_owned());
    }
    let file = root.join(PREFIX_FILE);
    if std::fs::symlink_metadata(&file).is_err() {
        let prefix = format!("rf{:08x}_", random_u32()?);
        // Unique per process and thread: several may get here at once.
        let tmp = root.join(format!(
            ".{PREFIX_FILE}.{}.{:08x}",
            std::process::id(),
            random_u32()?
        ));
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io("creating", &tmp))?;
        f.write_all(prefix.as_bytes())
            .and_then(|()| f.sync_all())
            .map_err(io("writing", &tmp))?;
        drop(f);
        let linked = std::fs::hard_link(&tmp, &file);
        let _ = std::fs::remove_file(&tmp);
        match linked {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
            Err(e) => return Err(io("creating", &file)(e)),
        }
    }
    read_prefix_file(&file)
}

fn read_prefix_file(file: &Path) -> Result<String, SecureError> {
    let path = file.display().to_string();
    let meta = std::fs::symlink_metadata(file).map_err(io("reading", file))?;
    if !meta.file_type().is_file() || meta.uid() != euid() || meta.mode() & 0o077 != 0 {
        return Err(SecureError::Prefix {
            path,
            reason: format!(
                "must be a regular file of uid {} with mode 0600 (found uid {}, mode {:04o}); remove it to let roadfuse choose a new prefix",
                euid(),
                meta.uid(),
                meta.mode() & 0o7777
            ),
        });
    }
    let text = std::fs::read_to_string(file).map_err(io("reading", file))?;
    let p = text.trim();
    if !valid_prefix(p) {
        return Err(SecureError::Prefix {
            path,
            reason: format!(
                "{p:?} is not a prefix (1 to 32 characters of [A-Za-z0-9_-]); remove the file to let roadfuse choose a new one"
            ),
        });
    }
    Ok(p.to_owned())
}

/// One `/dev/shm` file of a prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShmFile {
    /// Full path.
    pub path: PathBuf,
    /// Owner uid.
    pub uid: u32,
    /// Permission bits.
    pub mode: u32,
    /// Size, bytes.
    pub size: u64,
    /// Whether it is a regular file.
    pub regular: bool,
}

/// Every `/dev/shm` file whose name starts with `prefix` (none for an empty prefix).
pub fn prefix_files(prefix: &str) -> Vec<ShmFile> {
    let mut out = Vec::new();
    if prefix.is_empty() {
        return out;
    }
    let Ok(entries) = std::fs::read_dir(SHM_DIR) else {
        return out;
    };
    for e in entries.flatten() {
        if !e.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let path = e.path();
        if let Ok(m) = std::fs::symlink_metadata(&path) {
            out.push(ShmFile {
                path,
                uid: m.uid(),
                mode: m.mode() & 0o7777,
                size: m.len(),
                regular: m.file_type().is_file(),
            });
        }
    }
    out.sort_by(|a, b| a.path.cmp(&b.path));
    out
}

/// Refuses the prefix when one of its `/dev/shm` files is not as this user's iceoryx2 leaves
/// it: not a regular file, owned by another uid, with group/other permission bits, or
/// readable but empty (iceoryx2 would wait for it forever). Files still being initialised by
/// another process of the deployment (owner write-only) are left alone.
pub fn check_shm(prefix: &str, prefix_file: &Path) -> Result<(), SecureError> {
    let uid = euid();
    for f in prefix_files(prefix) {
        let reason = if !f.regular {
            Some("not a regular file")
        } else if f.uid != uid {
            Some("owned by another user")
        } else if f.mode & 0o077 != 0 {
            Some("readable or writable by other users")
        } else if f.size == 0 && f.mode & 0o400 != 0 {
            Some("empty (a truncated segment makes iceoryx2 wait forever)")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(SecureError::Tampered {
                file: f.path.display().to_string(),
                reason,
                owner: f.uid,
                mode: f.mode,
                size: f.size,
                uid,
                prefix: prefix.to_owned(),
                prefix_file: prefix_file.display().to_string(),
            });
        }
    }
    Ok(())
}

/// The `/dev/shm` path of the `global_mgmt` segment iceoryx2 0.10 uses for `cfg`'s prefix.
pub fn global_mgmt_path(cfg: &Config) -> PathBuf {
    let (ma, mi, pa) = ICEORYX2_VERSION;
    let prefix = String::from_utf8_lossy(cfg.global.prefix.as_bytes()).into_owned();
    let suffix =
        String::from_utf8_lossy(cfg.global.node.global_mgmt_suffix.as_bytes()).into_owned();
    Path::new(SHM_DIR).join(format!(
        "{prefix}{GLOBAL_MGMT_TYPE_HASH}_node.{ma}_{mi}_{pa}{suffix}"
    ))
}

/// Creates the prefix's `global_mgmt` segment with mode 0600 before iceoryx2 would create it
/// world-writable: 16 bytes, the version word iceoryx2 0.10 checks and a zero node counter,
/// written while the file is owner-write-only (iceoryx2's own "not yet initialised" state) and
/// then made 0600. Returns whether it created the file (false: it exists already).
pub fn precreate_global_mgmt(cfg: &Config) -> Result<bool, SecureError> {
    let path = global_mgmt_path(cfg);
    let mut f = match std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o200)
        .open(&path)
    {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => return Ok(false),
        Err(e) => return Err(io("creating", &path)(e)),
    };
    let (ma, mi, pa) = ICEORYX2_VERSION;
    let version = (u64::from(ma) << 32) | (u64::from(mi) << 16) | u64::from(pa);
    let mut bytes = [0u8; 16];
    bytes[..8].copy_from_slice(&version.to_ne_bytes());
    f.write_all(&bytes).map_err(io("writing", &path))?;
    f.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(io("chmod 0600", &path))?;
    Ok(true)
}

/// Removes group/other permission bits from every `/dev/shm` file of `prefix` owned by this
/// user (a safety net behind [`precreate_global_mgmt`]); returns the files changed.
pub fn restrict_prefix_files(prefix: &str) -> Vec<PathBuf> {
    let uid = euid();
    let mut changed = Vec::new();
    for f in prefix_files(prefix) {
        if f.regular && f.uid == uid && f.mode & 0o077 != 0 {
            let mode = f.mode & 0o700;
            if std::fs::set_permissions(&f.path, std::fs::Permissions::from_mode(mode)).is_ok() {
                changed.push(f.path);
            }
        }
    }
    changed
}

/// A deployment's resolved, checked root and prefix.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Deployment {
    /// The root folder (0700, ours).
    pub root: RootState,
    /// The prefix.
    pub prefix: String,
}

impl Deployment {
    /// Resolves and checks the root ([`resolve_root`], [`prepare_root`]) and the prefix
    /// ([`deployment_prefix`]).
    pub fn prepare(root: Option<&Path>, prefix: Option<&str>) -> Result<Self, SecureError> {
        let root = prepare_root(&resolve_root(root))?;
        let prefix = deployment_prefix(&root.path, prefix)?;
        Ok(Self { root, prefix })
    }

    /// Where the prefix is stored.
    pub fn prefix_file(&self) -> PathBuf {
        self.root.path.join(PREFIX_FILE)
    }
}

pub(crate) fn describe(files: &[ShmFile]) -> String {
    if files.is_empty() {
        return "none".into();
    }
    files
        .iter()
        .map(|f| {
            format!(
                "{} (uid {}, mode {:04o}, {} bytes)",
                f.path.display(),
                f.uid,
                f.mode,
                f.size
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}
