"""Demonstrations for learned policies: collection (the scripted reference policy on freshly
sampled scenes) and the data set on disk (LeRobot's layout)."""
