//! Files: versioned restart files holding the whole state (particle files in `x y z r` form
//! are read and written by the Python layer).
pub mod restart;
