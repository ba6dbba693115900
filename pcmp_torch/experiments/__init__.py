"""The paper's experiments (section 4) on the MuJoCo robots; the CLI calls these."""
