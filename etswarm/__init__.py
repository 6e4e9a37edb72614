"""etswarm: distributed mixed time- and event-triggered observers (placeholder, see API below)."""
