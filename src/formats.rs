//! The file formats the daemon reads and writes besides its takes: BVH, characters (glTF/GLB, BVH), glTF, FBX, Foxglove schemas, Leap
//! recordings, and the two file disciplines every reader and writer uses (bounded reading, atomic output).

pub mod bvh;
pub mod character;
pub mod character_bvh;
pub mod fbx;
pub mod files;
pub mod foxglove;
pub mod gltf_export;
pub mod leap;
pub mod outfile;
pub mod scratch;
