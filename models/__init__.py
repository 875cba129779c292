"""Package data: the MuJoCo model files (installed as ``sim.models``)."""
