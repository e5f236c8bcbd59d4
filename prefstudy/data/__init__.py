"""Users and data (notebooks 03-04, 09): simulated users and their calibration, the dataset D
and its splits, PMF targets, the exact posterior, the baselines, and sessions with people."""
