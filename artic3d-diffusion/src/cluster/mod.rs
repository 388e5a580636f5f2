//! Clustering of image descriptors (spec §2.4–2.8): k-means, PCA, foreground by
//! co-segmentation, and the edge-aware refinement of a cell-level foreground. Plain arrays
//! in, plain arrays out, so any feature source can use them.

pub mod coseg;
pub mod kmeans;
pub mod pca;
pub mod refine;
