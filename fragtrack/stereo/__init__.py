"""Two-view geometry of detections: epipolar matching (:mod:`.matching`) and triangulation
(:mod:`.triangulation`)."""
