"""Controllers: tip angle (eq 6.1), contact force PID (ch. 4), motion compensation (eq 6.2)."""
