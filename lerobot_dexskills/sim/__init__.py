"""The MuJoCo twin of the DexSkills setup: scene, Pinocchio kinematics and IK."""
