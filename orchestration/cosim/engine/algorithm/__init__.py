"""Master algorithms (Jacobi, Gauss-Seidel) and the bus between slaves."""
