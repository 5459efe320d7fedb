"""Query planning: target terms, GMM approximation, multi-start IPOPT, active-learning loop."""
