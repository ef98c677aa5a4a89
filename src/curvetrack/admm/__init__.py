"""ADMM agents (Algorithm 4.1) and the ADMM example of Sec. 2.6.1."""
