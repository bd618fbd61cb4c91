"""Camera vision: tip markers (``track_markers``) and catheter shape (``extract_centerline``)."""
from slave.vision.centerline import CenterlineNotFound, extract_centerline, extract_centerline_detailed
from slave.vision.markers import LossReason, track_markers, track_markers_detailed

__all__ = ["track_markers", "track_markers_detailed", "LossReason",
           "extract_centerline", "extract_centerline_detailed", "CenterlineNotFound"]
