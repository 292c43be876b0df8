//! The iceoryx2 configuration of the roadfuse processes: loading `<config-dir>/iceoryx2.toml`
//! (or iceoryx2's defaults) with the deployment's prefix and root, refusing keys iceoryx2 0.10
//! does not know (its own loader ignores them silently).

use std::path::Path;

use iceoryx2::prelude::*;

use super::TransportError;

/// Every key path (`a.b.c`) of a TOML value's tables, leaves and sub-tables alike.
fn key_paths(v: &toml::Value, at: &str, out: &mut Vec<String>) {
    if let toml::Value::Table(t) = v {
        for (k, sub) in t {
            let p = if at.is_empty() {
                k.clone()
            } else {
                format!("{at}.{k}")
            };
            key_paths(sub, &p, out);
            out.push(p);
        }
    }
}

/// iceoryx2 0.10's `Config` as TOML, every optional key set, so that its key tree is complete.
fn reference_config() -> Option<toml::Value> {
    let mut c = Config::default();
    c.global.service.flatbuffer_schema_path = iceoryx2::prelude::Path::new(b"/").ok();
    c.defaults.event.deadline = Some(core::time::Duration::from_secs(1));
    c.defaults.event.notifier_created_event = Some(0);
    c.defaults.event.notifier_dropped_event = Some(0);
    c.defaults.event.notifier_dead_event = Some(0);
    toml::Value::try_from(&c).ok()
}

/// Every problem of an iceoryx2 configuration file, each as `file: message`: unreadable, not
/// TOML, a key iceoryx2 0.10 does not know (its own loader ignores them silently; all are
/// listed), or a value of the wrong type. Empty: the file is valid.
pub fn check_ipc_config_file(path: &Path) -> Vec<String> {
    let origin = path.display();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return vec![format!("{origin}: cannot read it: {e}")],
    };
    let value: toml::Value = match toml::from_str(&text) {
        Ok(v) => v,
        Err(e) => return vec![format!("{origin}: {}", e.to_string().trim())],
    };
    let mut problems = Vec::new();
    let mut known = Vec::new();
    if let Some(r) = reference_config() {
        key_paths(&r, "", &mut known);
    }
    let mut keys = Vec::new();
    key_paths(&value, "", &mut keys);
    keys.sort();
    for k in &keys {
        let parent_unknown = k
            .rsplit_once('.')
            .is_some_and(|(parent, _)| !known.iter().any(|n| n == parent));
        if !known.iter().any(|n| n == k) && !parent_unknown {
            problems.push(format!(
                "{origin}: unknown key `{k}` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
            ));
        }
    }
    if let Err(e) = toml::from_str::<Config>(&text) {
        problems.push(format!("{origin}: {}", e.to_string().trim()));
    }
    problems
}

/// Loads the iceoryx2 configuration every roadfuse process uses (`<config-dir>/iceoryx2.toml`),
/// refusing unknown keys ([`check_ipc_config_file`]), with an optional prefix and root folder
/// override: the processes always pass their deployment's ([`crate::secure`]), so that
/// parallel deployments and tests never share services.
pub fn ipc_config(
    path: &Path,
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    let err = config_error(path);
    let problems = check_ipc_config_file(path);
    if !problems.is_empty() {
        return Err(err(problems.join("\n")));
    }
    let text = path
        .to_str()
        .ok_or_else(|| err("path is not UTF-8".into()))?;
    let file = FilePath::new(text.as_bytes()).map_err(|e| err(format!("{e:?}")))?;
    let cfg = Config::from_file(&file).map_err(|e| err(format!("{e:?}")))?;
    with_overrides(cfg, path, prefix, root)
}

/// The iceoryx2 configuration of a process whose configuration folder has no `iceoryx2.toml`:
/// iceoryx2 0.10's defaults (what the shipped file holds) with the deployment's prefix and
/// root.
pub fn ipc_default_config(
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    with_overrides(
        Config::default(),
        Path::new("(iceoryx2 defaults)"),
        prefix,
        root,
    )
}

/// The [`TransportError::Config`] of `path` for a reason.
fn config_error(path: &Path) -> impl Fn(String) -> TransportError + '_ {
    move |reason| TransportError::Config {
        path: path.display().to_string(),
        reason,
    }
}

fn with_overrides(
    mut cfg: Config,
    path: &Path,
    prefix: Option<&str>,
    root: Option<&Path>,
) -> Result<Config, TransportError> {
    let err = config_error(path);
    if let Some(p) = prefix {
        cfg.global.prefix =
            FileName::new(p.as_bytes()).map_err(|e| err(format!("prefix {p:?}: {e:?}")))?;
    }
    if let Some(r) = root {
        let r = r.to_str().ok_or_else(|| err("root is not UTF-8".into()))?;
        let mut r = r.to_owned();
        if !r.ends_with('/') {
            r.push('/');
        }
        let p = iceoryx2::prelude::Path::new(r.as_bytes())
            .map_err(|e| err(format!("root {r:?}: {e:?}")))?;
        cfg.global.set_root_path(&p);
    }
    Ok(cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped_config() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/iceoryx2.toml")
    }

    #[test]
    fn shipped_iceoryx2_config_loads_with_the_roadfuse_prefix() {
        let path = shipped_config();
        assert_eq!(check_ipc_config_file(&path), Vec::<String>::new());
        let cfg = ipc_config(&path, None, None).expect("shipped config loads");
        assert_eq!(cfg.global.prefix.as_bytes(), b"roadfuse_");
        assert_eq!(cfg.global.root_path().as_bytes(), b"/run/roadfuse/");
        let mut expected = Config::default();
        expected.global.prefix = cfg.global.prefix;
        expected.global.set_root_path(cfg.global.root_path());
        assert_eq!(
            cfg, expected,
            "config/iceoryx2.toml: iceoryx2 defaults except the prefix and the root path"
        );
        let o =
            ipc_config(&path, Some("rf_test_"), Some(Path::new("/tmp/rf-root"))).expect("override");
        assert_eq!(o.global.prefix.as_bytes(), b"rf_test_");
        assert_eq!(o.global.root_path().as_bytes(), b"/tmp/rf-root/");
        assert!(ipc_config(Path::new("/nonexistent.toml"), None, None).is_err());
    }

    #[test]
    fn unknown_iceoryx2_keys_are_all_listed_with_file_and_key() {
        let dir = std::env::temp_dir().join(format!("rf-iox-keys-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let file = dir.join("iceoryx2.toml");
        let shipped = std::fs::read_to_string(shipped_config()).expect("shipped");
        // Three misspellings iceoryx2's own loader accepts silently, one of them a whole table,
        // plus the optional keys iceoryx2 knows but does not write by default.
        let text = shipped
            .replace(
                "prefix = \"roadfuse_\"",
                "prefix = \"roadfuse_\"\nroot_path = \"/x/\"",
            )
            .replace(
                "max-subscribers = 8",
                "max-subscribers = 8\nmax-subscriber = 9",
            )
            + "\n[defaults.event.deadline]\nsecs = 1\nnanos = 0\n\n[global.nodes]\ndirectory = \"n\"\n";
        std::fs::write(&file, &text).expect("write");
        // iceoryx2 itself loads it without a word.
        let fp = FilePath::new(file.to_str().expect("utf-8").as_bytes()).expect("path");
        assert!(
            Config::from_file(&fp).is_ok(),
            "iceoryx2 ignores unknown keys"
        );
        let problems = check_ipc_config_file(&file);
        let f = file.display().to_string();
        assert_eq!(
            problems,
            vec![
                format!(
                    "{f}: unknown key `defaults.publish-subscribe.max-subscriber` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
                format!(
                    "{f}: unknown key `global.nodes` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
                format!(
                    "{f}: unknown key `global.root_path` (iceoryx2 0.10 would ignore it silently; see its default config for the keys)"
                ),
            ]
        );
        let e = ipc_config(&file, None, None)
            .expect_err("refused")
            .to_string();
        assert!(
            e.contains("global.root_path") && e.contains("global.nodes"),
            "{e}"
        );
        // A wrong type is reported too, with the file.
        std::fs::write(
            &file,
            shipped.replace("max-subscribers = 8", "max-subscribers = \"8\""),
        )
        .expect("write");
        let problems = check_ipc_config_file(&file);
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert!(
            problems[0].starts_with(&format!("{f}: ")) && problems[0].contains("max-subscribers"),
            "{problems:?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
