//! Named f32 tensors saved as one safetensors file (little-endian F32).

use crate::error::LearnError;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Named tensors, each a shape and its row-major f32 data.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TensorStore {
    tensors: BTreeMap<String, (Vec<usize>, Vec<f32>)>,
    origin: PathBuf,
}

impl TensorStore {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds (or replaces) a tensor; `data.len()` must equal the product of `shape`.
    pub fn insert(
        &mut self,
        name: impl Into<String>,
        shape: Vec<usize>,
        data: Vec<f32>,
    ) -> Result<(), LearnError> {
        let name = name.into();
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(LearnError::Shape {
                what: format!("tensor {name} {shape:?}"),
                expected: n,
                found: data.len(),
            });
        }
        self.tensors.insert(name, (shape, data));
        Ok(())
    }

    /// Tensor names in sorted order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.tensors.keys().map(String::as_str)
    }

    /// The shape of `name`, if the store has it.
    pub fn shape(&self, name: &str) -> Option<&[usize]> {
        self.tensors.get(name).map(|(s, _)| s.as_slice())
    }

    /// The data of `name`, checking its shape; the error names the file, tensor and shapes.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<&[f32], LearnError> {
        match self.tensors.get(name) {
            None => Err(LearnError::Mismatch {
                file: self.origin.clone(),
                field: name.to_string(),
                expected: format!("a tensor of shape {shape:?}"),
                found: "no such tensor".into(),
            }),
            Some((s, d)) if s.as_slice() == shape => Ok(d),
            Some((s, _)) => Err(LearnError::Mismatch {
                file: self.origin.clone(),
                field: format!("{name} shape"),
                expected: format!("{shape:?}"),
                found: format!("{s:?}"),
            }),
        }
    }

    /// The safetensors file's bytes (tensors in name order: the same store, the same bytes).
    pub fn to_bytes(&self) -> Result<Vec<u8>, LearnError> {
        let bytes: Vec<(String, Vec<u8>, Vec<usize>)> = self
            .tensors
            .iter()
            .map(|(k, (s, d))| {
                let b = d.iter().flat_map(|v| v.to_le_bytes()).collect();
                (k.clone(), b, s.clone())
            })
            .collect();
        let mut views = Vec::with_capacity(bytes.len());
        for (k, b, s) in &bytes {
            let v = TensorView::new(Dtype::F32, s.clone(), b).map_err(|e| LearnError::Weights {
                path: self.origin.clone(),
                message: format!("{k}: {e}"),
            })?;
            views.push((k.clone(), v));
        }
        safetensors::serialize(views, None).map_err(|e| LearnError::Weights {
            path: self.origin.clone(),
            message: e.to_string(),
        })
    }

    /// Writes the store to `path` (via a temporary file and a rename).
    pub fn save(&self, path: &Path) -> Result<(), LearnError> {
        write_atomic(path, &self.to_bytes()?)
    }

    /// Moves every tensor of `other` into this store (replacing tensors of the same name).
    pub fn absorb(&mut self, other: TensorStore) {
        self.tensors.extend(other.tensors);
    }

    /// Removes every tensor whose name starts with `prefix`; returns how many.
    pub fn remove_prefix(&mut self, prefix: &str) -> usize {
        let before = self.tensors.len();
        self.tensors.retain(|k, _| !k.starts_with(prefix));
        before - self.tensors.len()
    }

    /// Reads a store written by [`save`](Self::save); only F32 tensors are accepted.
    pub fn load(path: &Path) -> Result<Self, LearnError> {
        let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
        Self::from_bytes(&bytes, path)
    }

    /// Parses the bytes of a safetensors file read from `path` (named in errors).
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self, LearnError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| LearnError::Weights {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            if view.dtype() != Dtype::F32 {
                return Err(LearnError::Mismatch {
                    file: path.to_path_buf(),
                    field: format!("{name} dtype"),
                    expected: "F32".into(),
                    found: format!("{:?}", view.dtype()),
                });
            }
            let data = view
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            tensors.insert(name, (view.shape().to_vec(), data));
        }
        Ok(Self {
            tensors,
            origin: path.to_path_buf(),
        })
    }
}

/// Writes `data` to `path` through `path.tmp` and a rename, so a crash never leaves a torn file.
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<(), LearnError> {
    use std::io::Write;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::File::create(&tmp).map_err(|e| LearnError::io(&tmp, e))?;
    f.write_all(data).map_err(|e| LearnError::io(&tmp, e))?;
    f.sync_all().map_err(|e| LearnError::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| LearnError::io(path, e))
}
