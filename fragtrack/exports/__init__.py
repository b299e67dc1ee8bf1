"""Exports of a store's results to the formats of the field's tools (CSV, DLTdv/Argus, COCO,
COLMAP, OBJ/PLY/STL) and the animated scene of an experiment: one module per format, each a
writer of bytes from tables, records and meshes."""
