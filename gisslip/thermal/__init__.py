"""Mars surface thermal model and thermal-inertia fitting (see issue 3)."""
