//! Neighbour search: linked cells build Verlet lists with a skin.
//!
//! The pair list is a half list in CSR form. The particles are sorted by cell, z-major, and
//! grouped into slabs of z-layers; row i holds the partners j in the next slab along z, and
//! those in its own slab with j > i, so the force loop's slab s touches only slabs s and s + 1
//! (two colours, and about three layers of particles in use at a time). A rebuild that finds a
//! pair held by the other particle than before (it crossed a slab boundary, or the order
//! changed) carries its history over with the tangential spring reversed, the one part that
//! changes sign with the orientation. Contact history lives next to the list entries. The search range a_i + a_j + skin covers every contact that can carry force: in
//! Luding's law a contact exists only while the spheres overlap, so nothing adhesive reaches
//! beyond contact, and the rebuild criterion keeps every pair that can touch before the next
//! rebuild in the list.
pub mod cells;
pub mod history;
pub mod pairs;

pub use cells::CellGrid;
pub use history::HistoryStore;
pub use pairs::{PairList, WallList};
