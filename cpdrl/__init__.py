"""The composition root: command line, local launcher and in-process runner (the only code that
imports both the teacher and the student side)."""
