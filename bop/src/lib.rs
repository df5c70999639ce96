//! dcspose-bop: files in the BOP format (scene_camera.json, scene_gt.json, images, meshes,
//! result CSV). This is where the pipeline's file I/O lives, so that the vision core stays pure.
