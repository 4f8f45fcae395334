"""The block world (being written): tasks, pybullet scene, heightmap camera, Gymnasium env."""
