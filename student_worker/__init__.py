"""The student side: environments, the contextual recorder, the SB3 learner and its evaluation."""
