"""treemocap: real-time markerless motion capture from one camera by tree-based filtering."""

__version__ = "0.1.0"
