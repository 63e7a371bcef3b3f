"""The task: its model (A, B, gaps), the frames attached to it and families of layouts."""
