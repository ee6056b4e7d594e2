"""The teacher: curricula over task contexts, CP-DRL's ensembles, and the Zenoh service around them."""
