"""auv-sim: a MuJoCo testbed for REMUS depth control.

Sign convention (SNAME, used everywhere): world NED (z down, so depth = z); body axes x forward,
y starboard, z down; pitch theta positive bow-up; stern plane delta_s > 0 gives a bow-down moment,
so the vehicle dives. SI units, angles in radians unless a name says ``_deg``.
"""

__version__ = "0.1.0"
