"""Online controllers: the WN&CNet controller (and, later, tracking and transition)."""
