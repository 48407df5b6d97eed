"""State estimation: the paper's battlefield motion model and the EKF built on it."""
