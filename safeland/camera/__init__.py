"""Live camera sources (OpenCV devices, files, network streams; plug-in URI schemes)."""
