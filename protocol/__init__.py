"""The wire contract and the shared vocabulary of teacher and students: presets, episodes, messages."""
