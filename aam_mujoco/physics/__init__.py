"""Physics (layer 1): the eVTOL's MJCF parameters, the MuJoCo scene and world, rotors, broad phase, thrust controller
and the compiled per-step kernels."""
