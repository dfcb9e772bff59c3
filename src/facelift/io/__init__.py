"""Everything that touches disk: meshes, cases, JSON and atomic writes."""
