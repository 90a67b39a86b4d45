"""Camera and grid maths: the camera and its clip range (camera.py), the perspective grid
fixed to its frustum (perspective_grid.py), and the viewport's camera and progressive
refinement (viewport.py)."""
