"""Hardware drivers behind the ``slave.devices`` interfaces.

``zaber_binary.ZaberBinaryStage`` and ``zaber_ascii.ZaberAsciiStage`` (Actuator, over
pyserial, sharing ``stage.StreamingStage``), ``netft.NetFTSensor`` (ForceSensor, RDT over
UDP) and ``camera.CameraTipTracker`` on ``camera.Camera`` (TipTracker, OpenCV capture plus
``slave.vision.track_markers``).
"""
