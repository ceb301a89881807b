"""How it is rendered: EGL off-screen context, silhouettes/depth/part masks, the projection scorer."""
