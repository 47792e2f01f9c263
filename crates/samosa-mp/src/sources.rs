//! Trajectories from the dataset readers of `samosa-datasets`.

use crate::data::Track;
use samosa_datasets::{load_dataset, DatasetError, DatasetFormat, Sequence};
use std::path::Path;

impl From<Sequence> for Track {
    fn from(s: Sequence) -> Self {
        Track {
            name: s.name,
            boxes: s.boxes,
            visible: s.visible,
        }
    }
}

/// Loads every sequence of a data set as a track, in the reader's order.
pub fn load_tracks(format: DatasetFormat, root: &Path) -> Result<Vec<Track>, DatasetError> {
    Ok(load_dataset(format, root)?
        .into_iter()
        .map(Track::from)
        .collect())
}
