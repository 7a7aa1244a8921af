"""The scripted reference policy: a privileged-state skill executor that reads language.

It is a reference policy, not a VLA: it reads simulator state (never the BDDL goal) and
decides what to do from the instruction alone.
"""
