"""Readers of public datasets into questmaps records (Matterport3D ``.house`` files)."""
