"""What is read from finished runs: the round-robin tournament and the Shapley credit view."""
