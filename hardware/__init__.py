"""The serial hardware rig and its robot emulator."""
