//! Primitive libraries: one robot's lower-layer primitive MLPs and its L-to-F network, trained
//! once from primitive demonstrations and shared by every task model built on them (the
//! paper: "the lower-layer models can be easily modified and shared across different tasks").
//!
//! A library folder holds `library.json` ([`LibraryManifest`]) and `weights.safetensors`. Its
//! content hash is the SHA-256 of those two files' bytes: a task model records the hash it was
//! trained with, and an edited library (primitives added or removed) has another one.
//!
//! One normaliser per library: every task model built on it normalises with it. It is never
//! refitted (that would move every network's inputs); data outside the range it was fitted on
//! gives z-scores beyond it, which the networks extrapolate, and training reports how far.

use super::held_out::HeldOutError;
use super::manifest::{NetworkEntry, NetworkShape, PrimitiveSegment};
use super::store::{write_atomic, TensorStore};
use super::{names, Expectation, WEIGHTS_FILE};
use crate::error::LearnError;
use crate::kernels::Activation;
use crate::lower_target::LowerTarget;
use crate::normalise::Normaliser;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// File name of a library's manifest.
pub const LIBRARY_FILE: &str = "library.json";
/// Library format version written by this crate.
pub const LIBRARY_FORMAT_VERSION: u32 = 1;

/// One primitive of a library: where it was cut from and how well it predicts held-out data.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LibraryPrimitive {
    /// Stable id: its network is `primitive.{id}`; ids are never reused after a removal.
    pub id: usize,
    /// Task of the demonstration it was cut from.
    pub task: String,
    /// Content hash of the dataset holding that demonstration.
    pub dataset_hash: String,
    /// Episode index in that dataset.
    pub episode: usize,
    /// First servo tick (inclusive).
    pub start: usize,
    /// Last servo tick (exclusive).
    pub end: usize,
    /// Open-loop error on its task's held-out episodes beside persistence (`None`: the task
    /// had one episode, nothing was held out).
    pub held_out: Option<HeldOutError>,
}

/// `library.json`: everything needed to rebuild the library's networks and to check that a
/// task model fits it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LibraryManifest {
    /// [`LIBRARY_FORMAT_VERSION`] when written.
    pub format_version: u32,
    /// Robot name (the robot description's name).
    pub robot: String,
    /// Active joint count J.
    pub joints: usize,
    /// Joint names, in state order.
    pub joint_names: Vec<String>,
    /// Servo rate of the recordings, Hz.
    pub servo_rate_hz: f64,
    /// Servo ticks per model step.
    pub decimation: usize,
    /// Prediction horizon n the primitives read (`[F(k), F̂(k+1..k+n)]`), model steps.
    pub horizon: usize,
    /// Hidden-layer activation of every MLP.
    pub activation: Activation,
    /// What the primitives predict ([`LowerTarget`]).
    pub lower_target: LowerTarget,
    /// Whether the L-to-F MLP predicts `F(k+1) − F(k)`.
    pub residual_l_to_f: bool,
    /// The normalisation of every network built on the library (leader statistics).
    pub normaliser: Normaliser,
    /// Largest |z-score| of the library's own training data under that normaliser: new
    /// data beyond it is outside what the networks were trained on.
    pub largest_z: f32,
    /// Lower command limit per channel of the library's data, physical units.
    pub limits_lower: Vec<f32>,
    /// Upper command limit per channel, physical units.
    pub limits_upper: Vec<f32>,
    /// Stored networks: `l_to_f` and `primitive.{id}` for every primitive.
    pub networks: Vec<NetworkEntry>,
    /// The primitives, in table order.
    pub primitives: Vec<LibraryPrimitive>,
    /// Episodes (of the datasets they were recorded in) that served the primitive role: cut
    /// into primitives or held out to validate them.
    pub primitive_episodes: Vec<usize>,
    /// Their tasks, sorted.
    pub primitive_tasks: Vec<String>,
    /// The id the next added primitive gets.
    pub next_id: usize,
    /// The L-to-F MLP's held-out error, measured when the library was trained.
    pub l_to_f_held_out: Option<HeldOutError>,
    /// The training configuration, as JSON (sizes, epochs, segmentation, seed).
    pub training: serde_json::Value,
}

impl LibraryManifest {
    /// State channels 3·J.
    pub fn state_dim(&self) -> usize {
        3 * self.joints
    }

    /// The primitive table as a model's segments (`index` = the primitive's id).
    pub fn segments(&self) -> Vec<PrimitiveSegment> {
        self.primitives
            .iter()
            .map(|p| PrimitiveSegment {
                index: p.id,
                episode: p.episode,
                start: p.start,
                end: p.end,
            })
            .collect()
    }

    /// The primitives' layer widths (every primitive has the same), `None` with none left.
    pub fn primitive_sizes(&self) -> Option<&[usize]> {
        let first = self.primitives.first()?;
        let name = names::primitive(first.id);
        match &self.networks.iter().find(|n| n.name == name)?.shape {
            NetworkShape::Mlp { sizes } => Some(sizes),
            NetworkShape::Lstm { .. } => None,
        }
    }
}

/// A loaded (or freshly trained) library: manifest, tensors and content hash.
#[derive(Debug, Clone)]
pub struct Library {
    dir: PathBuf,
    manifest: LibraryManifest,
    store: TensorStore,
    hash: String,
}

impl Library {
    /// Bundles a manifest and its tensors, checking every network's tensors.
    pub fn new(manifest: LibraryManifest, store: TensorStore) -> Result<Self, LearnError> {
        let (json, weights) = encode(&manifest, &store)?;
        let lib = Self {
            dir: PathBuf::new(),
            hash: content_hash(&json, &weights),
            manifest,
            store,
        };
        lib.check(Path::new(LIBRARY_FILE))?;
        Ok(lib)
    }

    /// Reads a library folder and refuses it, naming file, field and value, if its format,
    /// robot, joint count or any tensor does not match.
    pub fn load(dir: &Path, expect: &Expectation) -> Result<Self, LearnError> {
        let mpath = dir.join(LIBRARY_FILE);
        let wpath = dir.join(WEIGHTS_FILE);
        let json = std::fs::read(&mpath).map_err(|e| LearnError::io(&mpath, e))?;
        let manifest: LibraryManifest =
            serde_json::from_slice(&json).map_err(|e| LearnError::Json {
                path: mpath.clone(),
                source: e,
            })?;
        expect.check(
            &mpath,
            (manifest.format_version, LIBRARY_FORMAT_VERSION),
            &manifest.robot,
            manifest.joints,
        )?;
        let weights = std::fs::read(&wpath).map_err(|e| LearnError::io(&wpath, e))?;
        let store = TensorStore::from_bytes(&weights, &wpath)?;
        let lib = Self {
            dir: dir.to_path_buf(),
            hash: content_hash(&json, &weights),
            manifest,
            store,
        };
        lib.check(&mpath)?;
        Ok(lib)
    }

    fn check(&self, mpath: &Path) -> Result<(), LearnError> {
        let m = &self.manifest;
        let d = m.state_dim();
        let bad = |field: String, expected: String, found: String| LearnError::Mismatch {
            file: mpath.to_path_buf(),
            field,
            expected,
            found,
        };
        super::check_channels(
            mpath,
            (m.joints, &m.joint_names),
            &m.normaliser,
            (&m.limits_lower, &m.limits_upper),
        )?;
        if m.decimation == 0 || m.horizon == 0 {
            return Err(bad(
                "decimation, horizon".into(),
                "≥ 1".into(),
                format!("{}, {}", m.decimation, m.horizon),
            ));
        }
        if m.primitives.is_empty() {
            return Err(bad(
                "primitives".into(),
                "at least one primitive".into(),
                "none".into(),
            ));
        }
        let lower = [(1 + m.horizon) * d, d];
        for p in &m.primitives {
            if p.id >= m.next_id {
                return Err(bad(
                    format!("primitives[id {}]", p.id),
                    format!("an id below next_id {}", m.next_id),
                    p.id.to_string(),
                ));
            }
            if m.primitives.iter().filter(|q| q.id == p.id).count() > 1 {
                return Err(bad(
                    "primitives".into(),
                    "distinct ids".into(),
                    format!("id {} twice", p.id),
                ));
            }
            let name = names::primitive(p.id);
            let Some(NetworkShape::Mlp { sizes }) =
                m.networks.iter().find(|n| n.name == name).map(|n| &n.shape)
            else {
                return Err(bad(
                    "networks".into(),
                    format!("an MLP entry named `{name}`"),
                    "none".into(),
                ));
            };
            if sizes.len() < 2 || [sizes[0], sizes[sizes.len() - 1]] != lower {
                return Err(bad(
                    format!("networks[{name}].sizes"),
                    format!("{} inputs and {} outputs", lower[0], lower[1]),
                    format!("{sizes:?}"),
                ));
            }
        }
        if !m.networks.iter().any(|n| n.name == names::L_TO_F) {
            return Err(bad(
                "networks".into(),
                format!("an entry named `{}`", names::L_TO_F),
                "none".into(),
            ));
        }
        for net in &m.networks {
            let NetworkShape::Mlp { sizes } = &net.shape else {
                return Err(bad(
                    format!("networks[{}].kind", net.name),
                    "mlp".into(),
                    "lstm".into(),
                ));
            };
            for k in 0..sizes.len().saturating_sub(1) {
                self.store.get(
                    &format!("{}.{k}.weight", net.name),
                    &[sizes[k], sizes[k + 1]],
                )?;
                self.store
                    .get(&format!("{}.{k}.bias", net.name), &[sizes[k + 1]])?;
            }
        }
        Ok(())
    }

    /// Writes the library into `dir` whole or not at all: into a fresh folder beside it,
    /// then renamed over `dir` (a crash or error leaves the previous library as it was).
    pub fn save(&mut self, dir: &Path) -> Result<(), LearnError> {
        let (json, weights) = encode(&self.manifest, &self.store)?;
        let name = dir
            .file_name()
            .map_or_else(|| "library".into(), |n| n.to_string_lossy().into_owned());
        let parent = match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let existed = dir.exists();
        if existed {
            refuse_foreign(dir)?;
        }
        std::fs::create_dir_all(&parent).map_err(|e| LearnError::io(&parent, e))?;
        let fresh = parent.join(format!(".{name}.writing-{}", std::process::id()));
        let old = parent.join(format!(".{name}.replaced-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&fresh);
        let written = (|| {
            std::fs::create_dir_all(&fresh).map_err(|e| LearnError::io(&fresh, e))?;
            write_atomic(&fresh.join(WEIGHTS_FILE), &weights)?;
            write_atomic(&fresh.join(LIBRARY_FILE), &json)?;
            if existed {
                // Files beside the library's own two (its training report, notes) move along.
                let entries = std::fs::read_dir(dir).map_err(|e| LearnError::io(dir, e))?;
                for e in entries.flatten() {
                    let n = e.file_name();
                    if n != LIBRARY_FILE && n != WEIGHTS_FILE {
                        std::fs::copy(e.path(), fresh.join(&n))
                            .map_err(|err| LearnError::io(e.path(), err))?;
                    }
                }
                std::fs::rename(dir, &old).map_err(|e| LearnError::io(dir, e))?;
            }
            Ok(())
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_dir_all(&fresh);
            return Err(e);
        }
        if let Err(e) = std::fs::rename(&fresh, dir) {
            if existed {
                let _ = std::fs::rename(&old, dir);
            }
            return Err(LearnError::io(dir, e));
        }
        if existed {
            let _ = std::fs::remove_dir_all(&old);
        }
        self.dir = dir.to_path_buf();
        self.hash = content_hash(&json, &weights);
        Ok(())
    }

    /// The manifest.
    pub fn manifest(&self) -> &LibraryManifest {
        &self.manifest
    }

    /// The tensors.
    pub fn store(&self) -> &TensorStore {
        &self.store
    }

    /// The folder it was loaded from or saved to (empty for a library only in memory).
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Content hash (`sha256:` and 64 hex digits) of its files as written.
    pub fn hash(&self) -> &str {
        &self.hash
    }

    /// Adds trained primitives (`(primitive, its entry, its MLP's tensors under the name
    /// `primitive.{id}`)`); their ids must be the next ones.
    /// `episodes` and `tasks` (those of the demonstrations they were cut from) join the
    /// primitive role's.
    pub fn add(
        &mut self,
        added: Vec<(LibraryPrimitive, NetworkEntry, TensorStore)>,
        episodes: impl IntoIterator<Item = usize>,
        tasks: Vec<String>,
    ) -> Result<(), LearnError> {
        let mut m = self.manifest.clone();
        m.primitive_episodes.extend(episodes);
        m.primitive_tasks.extend(tasks);
        m.primitive_tasks.sort();
        m.primitive_tasks.dedup();
        let mut store = self.store.clone();
        for (p, entry, tensors) in added {
            if p.id != m.next_id || entry.name != names::primitive(p.id) {
                return Err(LearnError::Mismatch {
                    file: self.dir.join(LIBRARY_FILE),
                    field: "next_id".into(),
                    expected: format!("new primitive {} named primitive.{0}", m.next_id),
                    found: format!("id {} named {}", p.id, entry.name),
                });
            }
            m.next_id += 1;
            m.primitives.push(p);
            m.networks.push(entry);
            store.absorb(tensors);
        }
        self.replace(m, store)
    }

    /// Removes the primitives with these ids; an unknown id or removing every primitive is
    /// refused (the library is then unchanged).
    pub fn remove(&mut self, ids: &[usize]) -> Result<(), LearnError> {
        let file = self.dir.join(LIBRARY_FILE);
        let have: Vec<usize> = self.manifest.primitives.iter().map(|p| p.id).collect();
        if let Some(id) = ids.iter().find(|id| !have.contains(id)) {
            return Err(LearnError::Mismatch {
                file,
                field: "primitives".into(),
                expected: format!("one of the ids {}", id_list(&have)),
                found: format!("id {id}"),
            });
        }
        if have.iter().all(|id| ids.contains(id)) {
            return Err(LearnError::Mismatch {
                file,
                field: "primitives".into(),
                expected: "at least one primitive left".into(),
                found: format!("all {} removed", have.len()),
            });
        }
        let mut m = self.manifest.clone();
        let mut store = self.store.clone();
        m.primitives.retain(|p| !ids.contains(&p.id));
        for &id in ids {
            let name = names::primitive(id);
            m.networks.retain(|n| n.name != name);
            store.remove_prefix(&format!("{name}."));
        }
        self.replace(m, store)
    }

    fn replace(&mut self, manifest: LibraryManifest, store: TensorStore) -> Result<(), LearnError> {
        let mut next = Library::new(manifest, store)?;
        next.dir = std::mem::take(&mut self.dir);
        *self = next;
        Ok(())
    }
}

/// Refuses to replace `dir` unless it is a library folder (it has a `library.json`) holding
/// files only, or an empty folder: saving a library over a dataset or a model by mistake must
/// not delete it.
fn refuse_foreign(dir: &Path) -> Result<(), LearnError> {
    let refuse = |found: String| LearnError::Mismatch {
        file: dir.to_path_buf(),
        field: "folder".into(),
        expected: format!(
            "a primitive library folder (with {LIBRARY_FILE}) or a new or empty one, to replace"
        ),
        found,
    };
    let entries: Vec<std::fs::DirEntry> = std::fs::read_dir(dir)
        .map_err(|e| LearnError::io(dir, e))?
        .flatten()
        .collect();
    if let Some(sub) = entries
        .iter()
        .find(|e| e.file_type().is_ok_and(|t| t.is_dir()))
    {
        return Err(refuse(format!(
            "a folder holding the folder {} (left as it was)",
            sub.file_name().to_string_lossy()
        )));
    }
    if !entries.is_empty() && !entries.iter().any(|e| e.file_name() == LIBRARY_FILE) {
        return Err(refuse(format!(
            "a folder of {} files without {LIBRARY_FILE} (left as it was)",
            entries.len()
        )));
    }
    Ok(())
}

/// `1, 2, 5–9, 12`: ascending ids with runs collapsed.
pub fn id_list(ids: &[usize]) -> String {
    let mut sorted = ids.to_vec();
    sorted.sort_unstable();
    let mut parts: Vec<String> = Vec::new();
    let mut k = 0;
    while k < sorted.len() {
        let mut e = k;
        while e + 1 < sorted.len() && sorted[e + 1] == sorted[e] + 1 {
            e += 1;
        }
        parts.push(if e > k + 1 {
            format!("{}–{}", sorted[k], sorted[e])
        } else if e == k + 1 {
            format!("{}, {}", sorted[k], sorted[e])
        } else {
            sorted[k].to_string()
        });
        k = e + 1;
    }
    parts.join(", ")
}

fn encode(m: &LibraryManifest, store: &TensorStore) -> Result<(Vec<u8>, Vec<u8>), LearnError> {
    let json = serde_json::to_vec_pretty(m).map_err(|e| LearnError::Json {
        path: PathBuf::from(LIBRARY_FILE),
        source: e,
    })?;
    Ok((json, store.to_bytes()?))
}

/// SHA-256 over the manifest's and the weights' bytes, each prefixed by its length.
fn content_hash(json: &[u8], weights: &[u8]) -> String {
    let mut h = Sha256::new();
    for part in [json, weights] {
        h.update((part.len() as u64).to_le_bytes());
        h.update(part);
    }
    let digest = h.finalize();
    let hex: String = digest.iter().map(|b| format!("{b:02x}")).collect();
    format!("sha256:{hex}")
}

/// Checks that the model described by `model` (its manifest file `model_file`) can run on
/// `lib`: the same robot, joints, rates, horizon, activation, lower-layer target and
/// normaliser. The error names both files and the field.
pub fn check_fits(
    model: &super::Manifest,
    model_file: &Path,
    lib: &Library,
) -> Result<(), LearnError> {
    let l = &lib.manifest;
    let lib_file = lib.dir.join(LIBRARY_FILE);
    let differ = |field: &str, m: String, v: String| LearnError::Mismatch {
        file: model_file.to_path_buf(),
        field: field.into(),
        expected: format!("{v} (as in the library {})", lib_file.display()),
        found: m,
    };
    let pairs: [(&str, String, String); 8] = [
        ("robot", model.robot.clone(), l.robot.clone()),
        ("joints", model.joints.to_string(), l.joints.to_string()),
        (
            "joint_names",
            model.joint_names.join(","),
            l.joint_names.join(","),
        ),
        (
            "servo_rate_hz",
            model.servo_rate_hz.to_string(),
            l.servo_rate_hz.to_string(),
        ),
        (
            "decimation",
            model.decimation.to_string(),
            l.decimation.to_string(),
        ),
        ("horizon", model.horizon.to_string(), l.horizon.to_string()),
        (
            "activation",
            format!("{:?}", model.activation),
            format!("{:?}", l.activation),
        ),
        (
            "lower_target",
            format!("{:?}", model.lower_target),
            format!("{:?}", l.lower_target),
        ),
    ];
    for (field, m, v) in pairs {
        if m != v {
            return Err(differ(field, m, v));
        }
    }
    if model.residual_l_to_f != l.residual_l_to_f {
        return Err(differ(
            "residual_l_to_f",
            model.residual_l_to_f.to_string(),
            l.residual_l_to_f.to_string(),
        ));
    }
    if model.normaliser != l.normaliser {
        return Err(differ(
            "normaliser",
            "another normaliser".into(),
            "the library's".into(),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_lists_collapse_runs() {
        assert_eq!(id_list(&[9, 1, 2, 5, 6, 7, 8, 12]), "1, 2, 5–9, 12");
        assert_eq!(id_list(&[3]), "3");
        assert_eq!(id_list(&[]), "");
    }
}
