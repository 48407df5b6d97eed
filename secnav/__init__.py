"""secnav: a physics-simulated UGV testbed for GPS-denied, landmark-based navigation."""
