"""Small shared helpers (seed specs, atomic file writes)."""
