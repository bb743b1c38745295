width: 640
height: 360
fx: 457.0073621574767
fy: 457.0073621574767
cx: 320.0
cy: 180.0
mount: {roll: 0.0, pitch: -40.0, yaw: 0.0}
