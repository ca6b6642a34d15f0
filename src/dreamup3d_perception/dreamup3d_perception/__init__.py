"""DreamUp3D: unsupervised object-centric 3D scene model (segmentation, 6D pose, latents, shape) served as a ROS 2 node."""
