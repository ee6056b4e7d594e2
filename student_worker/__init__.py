"""The student side: environments, the contextual recorder, the SB3 learner and its evaluation."""

EXIT_REFUSED = 3  # `cpdrl worker`'s exit code when the teacher refuses it: final, a launcher does not restart it
