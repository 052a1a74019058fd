//! A model's files as uploaded: the description (MJCF or URDF) and whatever it names
//! (included XML, meshes), by path relative to the upload's root.

use std::collections::BTreeMap;
use std::path::{Component, Path, PathBuf};

use sha2::{Digest, Sha256};

use super::ModelError;

/// The files of one model. Paths are relative, with `/` separators, and stay inside the
/// upload: [`ModelFiles::new`] refuses any other.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ModelFiles {
    main: String,
    files: BTreeMap<String, Vec<u8>>,
}

impl ModelFiles {
    /// `main` names the description among `files`.
    pub fn new(main: &str, files: BTreeMap<String, Vec<u8>>) -> Result<Self, ModelError> {
        let mut clean = BTreeMap::new();
        for (path, bytes) in files {
            let normal = normalize(&path)?;
            if clean.insert(normal.clone(), bytes).is_some() {
                return Err(ModelError::Path {
                    path,
                    reason: format!("names the same file as another entry ({normal})"),
                });
            }
        }
        let main = normalize(main)?;
        if !clean.contains_key(&main) {
            return Err(ModelError::Path {
                path: main,
                reason: "the description is not among the files".into(),
            });
        }
        Ok(Self { main, files: clean })
    }

    /// The description `main` and every file it names, read through `read` (a path
    /// relative to the description's directory to its bytes): the files are found by
    /// checking the set and adding what the check finds missing, until nothing is.
    pub fn collect(
        main: &str,
        limits: &super::ModelLimits,
        mut read: impl FnMut(&str) -> std::io::Result<Vec<u8>>,
    ) -> Result<Self, ModelError> {
        let unreadable = |path: &str, e: std::io::Error| ModelError::Path {
            path: path.into(),
            reason: format!("cannot be read: {e}"),
        };
        let main = normalize(main)?;
        let mut files = BTreeMap::new();
        files.insert(main.clone(), read(&main).map_err(|e| unreadable(&main, e))?);
        loop {
            let set = Self::new(&main, files.clone())?;
            match super::check::check(&set, limits) {
                Err(ModelError::Missing { path, .. }) if !files.contains_key(&path) => {
                    let bytes = read(&path).map_err(|e| unreadable(&path, e))?;
                    files.insert(path, bytes);
                }
                // Other problems are the loader's to report, with the whole set.
                _ => return Ok(set),
            }
        }
    }

    /// A model of one file.
    pub fn single(name: &str, text: &str) -> Result<Self, ModelError> {
        Self::new(
            name,
            BTreeMap::from([(name.to_string(), text.as_bytes().to_vec())]),
        )
    }

    /// The same files with `text` added under `name` as the description: how a
    /// translated description is checked.
    pub fn with_description(&self, name: &str, text: &str) -> Result<Self, ModelError> {
        let mut files = self.files.clone();
        if files
            .insert(name.to_string(), text.as_bytes().to_vec())
            .is_some()
        {
            return Err(ModelError::Path {
                path: name.into(),
                reason: "is a name this service reserves".into(),
            });
        }
        Self::new(name, files)
    }

    pub fn main(&self) -> &str {
        &self.main
    }

    pub fn files(&self) -> &BTreeMap<String, Vec<u8>> {
        &self.files
    }

    pub fn get(&self, path: &str) -> Option<&[u8]> {
        self.files.get(path).map(Vec::as_slice)
    }

    pub fn total_bytes(&self) -> u64 {
        self.files.values().map(|b| b.len() as u64).sum()
    }

    /// The model's content address: sha256 over each file's path and sha256, in path
    /// order, and the main file's path. The same files give the same id however they were
    /// packed (one multipart request or an archive).
    pub fn id(&self) -> String {
        let mut h = Sha256::new();
        h.update(b"gage-model-v1\n");
        h.update(self.main.as_bytes());
        h.update(b"\n");
        for (path, bytes) in &self.files {
            h.update(path.as_bytes());
            h.update(b"\0");
            h.update(Sha256::digest(bytes));
        }
        hex::encode(h.finalize())
    }

    /// The description's format, by its extension and root element.
    pub fn format(&self) -> Result<Format, ModelError> {
        let ext = Path::new(&self.main)
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("urdf") => Ok(Format::Urdf),
            Some("xml") | Some("mjcf") => {
                let text = self.text(&self.main)?;
                if text.contains("<robot") && !text.contains("<mujoco") {
                    Ok(Format::Urdf)
                } else {
                    Ok(Format::Mjcf)
                }
            }
            _ => Err(ModelError::Path {
                path: self.main.clone(),
                reason: "the description must end in .xml (MJCF) or .urdf".into(),
            }),
        }
    }

    /// A file as UTF-8 text.
    pub fn text(&self, path: &str) -> Result<&str, ModelError> {
        let bytes = self.get(path).ok_or_else(|| ModelError::Missing {
            path: path.into(),
            by: self.main.clone(),
        })?;
        std::str::from_utf8(bytes).map_err(|e| ModelError::Xml {
            file: path.into(),
            message: format!("not UTF-8: {e}"),
        })
    }

    /// Writes the files under `dir` (which must exist), for the loaders, which resolve
    /// includes and meshes on disk.
    pub fn write_to(&self, dir: &Path) -> std::io::Result<()> {
        for (path, bytes) in &self.files {
            let target = dir.join(path);
            if let Some(parent) = target.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(target, bytes)?;
        }
        Ok(())
    }
}

/// Whether `s` has the shape of a model id: 64 lowercase hex digits (a sha256).
pub fn is_id(s: &str) -> bool {
    s.len() == 64
        && s.bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
}

/// The formats a description may have.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Format {
    Mjcf,
    Urdf,
}

/// `path` as a clean relative path with `/` separators; refused when it is absolute or
/// would leave the upload (`..`), so a model cannot read the server's files.
pub fn normalize(path: &str) -> Result<String, ModelError> {
    let refuse = |reason: &str| ModelError::Path {
        path: path.into(),
        reason: reason.into(),
    };
    if path.is_empty() {
        return Err(refuse("is empty"));
    }
    if path.contains('\\') || path.contains('\0') {
        return Err(refuse("may not contain a backslash or a NUL"));
    }
    let mut parts = PathBuf::new();
    for c in Path::new(path).components() {
        match c {
            Component::Normal(p) => parts.push(p),
            Component::CurDir => {}
            Component::ParentDir => return Err(refuse("leaves the upload (`..`)")),
            Component::RootDir | Component::Prefix(_) => {
                return Err(refuse("must be relative to the upload"))
            }
        }
    }
    let s = parts.to_string_lossy().into_owned();
    if s.is_empty() {
        return Err(refuse("names no file"));
    }
    Ok(s)
}

/// `reference` (as written in the file `from`, with the directory prefix `dir` that the
/// description's compiler settings add) resolved against the upload's root.
pub fn resolve(from: &str, dir: Option<&str>, reference: &str) -> Result<String, ModelError> {
    let base = Path::new(from).parent().unwrap_or(Path::new(""));
    let mut joined = base.to_path_buf();
    if let Some(d) = dir {
        joined.push(d);
    }
    joined.push(reference);
    normalize(&joined.to_string_lossy()).map_err(|e| match e {
        ModelError::Path { reason, .. } => ModelError::Path {
            path: format!("{reference} (named in {from})"),
            reason,
        },
        other => other,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_stay_inside_the_upload() {
        assert_eq!(normalize("./a/b.stl").unwrap(), "a/b.stl");
        assert!(normalize("../etc/passwd").is_err());
        assert!(normalize("/etc/passwd").is_err());
        assert!(normalize("a/../../b").is_err());
        assert!(normalize("a\\b").is_err());
        assert_eq!(
            resolve("robot.xml", Some("meshes"), "leg.stl").unwrap(),
            "meshes/leg.stl"
        );
        assert_eq!(
            resolve("sub/robot.xml", None, "./leg.stl").unwrap(),
            "sub/leg.stl"
        );
        assert!(resolve("robot.xml", None, "../leg.stl").is_err());
    }

    #[test]
    fn the_id_depends_on_contents_not_packing() {
        let a = ModelFiles::new(
            "r.xml",
            BTreeMap::from([
                ("r.xml".to_string(), b"<mujoco/>".to_vec()),
                ("./m/a.stl".to_string(), vec![1, 2, 3]),
            ]),
        )
        .unwrap();
        let b = ModelFiles::new(
            "./r.xml",
            BTreeMap::from([
                ("m/a.stl".to_string(), vec![1, 2, 3]),
                ("r.xml".to_string(), b"<mujoco/>".to_vec()),
            ]),
        )
        .unwrap();
        assert_eq!(a.id(), b.id());
        assert_eq!(a.id().len(), 64);
        let c = ModelFiles::new(
            "r.xml",
            BTreeMap::from([
                ("r.xml".to_string(), b"<mujoco/>".to_vec()),
                ("m/a.stl".to_string(), vec![1, 2, 4]),
            ]),
        )
        .unwrap();
        assert_ne!(a.id(), c.id());
        assert!(ModelFiles::single("r.xml", "<mujoco/>").is_ok());
        assert!(ModelFiles::new("x.xml", BTreeMap::new()).is_err());
    }
}
