//! NAVSIM's own files, read without Python: metric caches (`metric_cache.pkl`, [`metric_cache`]), their folder
//! layout and metadata ([`cache_dir`]), submission pickles ([`submission`], read and written). Pickles are read by
//! an opcode interpreter that never imports or calls anything ([`pickle`]); shapely geometries are WKB ([`wkb`]).

pub mod cache_dir;
pub mod metric_cache;
pub mod pickle;
pub mod submission;
pub mod to_scene;
pub(crate) mod tree;
pub mod wkb;

pub use cache_dir::{list_cache, CacheEntry, CacheListing};
pub use metric_cache::{read_metric_cache, CacheError, MetricCache};
pub use submission::{parse_submission, read_submission, write_submission, NavsimSubmission, NavsimTrajectory};
