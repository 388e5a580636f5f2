//! The input collection ([`ImageSet`]), crops and resampling, and the collection at the
//! working resolution ([`Observations`]).

mod crop;
mod features;
mod image_set;
mod observations;

pub use crop::{Crop, downsample_mask, mask_box_crop, resample, sample_nearest};
pub use features::{
    BOX_TENSOR, FEATURES_TENSOR, FeatureMap, MAX_GRID_SIDE, SALIENCY_TENSOR, feature_path, read_feature_dir,
};
pub use image_set::{
    IMAGE_EXTENSIONS, ImageSet, InputImage, MASK_THRESHOLD, MIN_IMAGE_SIDE, find_named, list_images, read_mask,
};
pub use observations::Observations;
