//! The queries on an SVDAG (spec §11): its geometry as an ESVO-DAG
//! ([`crate::dag::esvo::from_svdag`], spec §11.5), so that every query of this module, and
//! its GPU kernel, answers on SVDAG files exactly as on octree files. The view holds one
//! sibling group per unique SVDAG node, so its size follows the DAG's, not the tree's.
//!
//! Results name voxels by level and integer coordinates as on an octree; their `node`
//! (descriptor dword) refers to the view's words, not to the SVDAG's.

use crate::dag::{DagError, Svdag};
use crate::format::ValidOctree;

/// The validated ESVO-DAG view of `d`'s geometry, for [`super::Query::new`].
pub fn view(d: &Svdag) -> Result<ValidOctree, DagError> {
    let o = crate::dag::esvo::from_svdag(d)?;
    o.into_valid().map_err(|e| DagError::Dag(format!("internal: the query view does not validate: {e}")))
}
