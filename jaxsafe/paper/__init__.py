"""The paper's Sect. 5 harness: its three experiments and the safety campaign.

Not part of the safety pipeline (limits -> ... -> controller): it runs the controller on the
paper's scenes and tasks (:mod:`jaxsafe.paper.experiments`, ``jaxsafe simulate``) and on
random and adversarial commands (:mod:`jaxsafe.paper.campaign`).
"""
