"""Estimators: sensorless contact force from the tip shape, tissue motion and its frequency."""
