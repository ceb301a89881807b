"""What is rendered: the 40-dim layout, skeleton and forward kinematics, body meshes, cameras, motions."""
