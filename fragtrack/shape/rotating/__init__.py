"""Fragments that turn: turning detection and the SfM chain of one fragment
(:mod:`.reconstruct`), Structure-from-Motion with pycolmap (:mod:`.sfm`) and silhouette
carving with its poses (:mod:`.carving`)."""
