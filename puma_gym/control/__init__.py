"""The thesis's control layer: joint reference, computed torque, SMC and CASIF laws, fuzzy
system, and the control stack that wires them to an avoidance method."""
