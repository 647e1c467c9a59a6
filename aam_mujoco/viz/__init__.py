"""Pictures (layer 1): the off-screen renderer (EGL), the MP4 writer and the replay of a saved run."""
