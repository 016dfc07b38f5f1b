"""The simulated rig backend: MuJoCo multibody and contact, hydraulics, sensor models."""
