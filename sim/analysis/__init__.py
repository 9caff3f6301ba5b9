"""The paper's analysis: every closed form (`theory`), the exact linear analysis of Eqs. 7-9
(`exact`), the predictions per phase (`predict`), the design procedure of Sec. VI (`design`), and their
text (`report`) and plots (`plots`).

Pure functions over numpy. May import: nutmon.sim.model, nutmon.schemas.
"""

__all__ = []
