"""The numbers the paper printed (``/work/shared/paper.txt``), kept as printed.

These are the *reference* values the reproduction is compared with; nothing
computed by this package is stored here.  Keys are the table's parameter
value; inner keys are our metric names (``paper_<name>`` in the tables).
Strings keep the paper's printed precision.
"""

from __future__ import annotations

#: Table 1 (Section 5.1): preset ``table1``, T=6, v_max=3.
TABLE1: dict[float, dict[str, str]] = {
    0.01: {"path_length": "14.697", "peak_acceleration": "1.316", "max_speed": "2.451",
           "kkt_residual": "8.9e-10", "iterations": "7"},
    0.1: {"path_length": "14.700", "peak_acceleration": "1.194", "max_speed": "2.460",
          "kkt_residual": "7.2e-10", "iterations": "8"},
    1.0: {"path_length": "14.734", "peak_acceleration": "0.842", "max_speed": "2.503",
          "kkt_residual": "6.5e-10", "iterations": "15"},
}

#: Table 2 (Section 5.2): preset ``tables2-5``, beta=0.1, v_max=3.  The paper's
#: "Min Clearance" equals our ``min_clearance_waypoints`` (see REPORT.md).
TABLE2: dict[int, dict[str, str]] = {
    4: {"path_length": "14.802", "peak_acceleration": "1.746", "max_speed": "4.014", "min_clearance": "0.170"},
    6: {"path_length": "14.801", "peak_acceleration": "1.119", "max_speed": "2.480", "min_clearance": "0.157"},
    8: {"path_length": "14.794", "peak_acceleration": "0.811", "max_speed": "1.858", "min_clearance": "0.151"},
    10: {"path_length": "14.790", "peak_acceleration": "0.600", "max_speed": "1.484", "min_clearance": "0.140"},
    12: {"path_length": "14.790", "peak_acceleration": "0.422", "max_speed": "1.235", "min_clearance": "0.128"},
}

#: Section 5.3 (the four scenarios), preset ``tables2-5``.
TABLE3: dict[str, dict[str, str]] = {
    "baseline": {"path_length": "14.80"},
    "offset": {"path_length": "14.14"},
    "two-obstacles": {"path_length": "16.16"},
    "diagonal": {"path_length": "14.14"},
}

#: Table 4 (Section 5.4, speed limit), preset ``tables2-5``, T=6, beta=0.1.
TABLE4: dict[float, dict[str, str]] = {
    2.4: {"path_length": "14.59", "max_speed": "2.824", "min_clearance": "0.070"},
    2.5: {"path_length": "14.80", "max_speed": "2.480", "min_clearance": "0.150"},
    2.7: {"path_length": "14.80", "max_speed": "2.480", "min_clearance": "0.150"},
    3.0: {"path_length": "14.80", "max_speed": "2.480", "min_clearance": "0.150"},
    4.0: {"path_length": "14.80", "max_speed": "2.480", "min_clearance": "0.150"},
}

#: Claims made in the text.
CLAIMS = {
    "kkt_tolerance": 1e-9,  # "All solutions meet the KKT conditions to within 10^-9"
    "accel_drop_percent": 36.0,  # beta 0.01 -> 1.0: "36 percent drop" of the maximum acceleration
    "path_increase_percent": 0.24,
    "min_speed_limit": 2.5,  # "2.5 m/s ... is the minimum required for clearing the obstacle"
    "scenario3_increase_m": 1.36,
    "clearance_floor_m": 0.13,  # Section 5.2: "Obstacle clearance is above 0.13 m for any number of T"
}
