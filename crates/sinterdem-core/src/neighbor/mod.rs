//! Neighbour search: linked cells build Verlet lists with a skin.
//!
//! The pair list is a half list in CSR form: row i holds the partners j with id_j > id_i
//! (orientation by the stable id, so a pair keeps its orientation, and its history its sign,
//! across cell reordering). Contact history and the per-pair force buffer live next to the list
//! entries. The search range a_i + a_j + skin covers every contact that can carry force: in
//! Luding's law a contact exists only while the spheres overlap, so nothing adhesive reaches
//! beyond contact, and the rebuild criterion keeps every pair that can touch before the next
//! rebuild in the list.
pub mod cells;
pub mod history;
pub mod pairs;

pub use cells::CellGrid;
pub use history::HistoryStore;
pub use pairs::{PairList, WallList};
