"""prefstudy: the reproducible companion to *Learning Human Preferences Over Robot Behavior
as Soft Planning Constraints* (Narcomey, Tsoi, Desai, Vázquez)."""

__version__ = "0.1.0"
