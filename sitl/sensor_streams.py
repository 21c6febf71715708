"""Camera, laser and collision streams attached to the SITL run loop (being written: issue 4)."""
