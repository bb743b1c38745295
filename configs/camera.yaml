# Camera model (DESIGN.md §2 schema; every tool reads and writes this layout).
width: 1280            # pixels
height: 720
fx: 1000.0             # pixels
fy: 1000.0
cx: 640.0
cy: 360.0
mount: {roll: 0.0, pitch: -90.0, yaw: 0.0}   # degrees, camera relative to the body; -90 = nadir
latency_s: 0.02        # exposure time = frame time - latency_s
# dist: [0, 0, 0, 0, 0]  # optional OpenCV k1 k2 p1 p2 k3
