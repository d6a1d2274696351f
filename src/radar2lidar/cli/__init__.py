"""The radar2lidar command line."""
