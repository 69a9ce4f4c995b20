"""Models: the matrices and nonlinear elements of the equations of motion."""
