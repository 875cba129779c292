"""Rigs in simulation: the kinematic rig and the MuJoCo rig."""
