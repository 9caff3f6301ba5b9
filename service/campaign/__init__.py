"""Monte-Carlo campaigns (`nutmon dispersion`): dispersed spacecraft, each run's exact analysis and
nonlinear simulation, the odds of meeting each requirement; on a local pool or a Dask cluster.
README.md here says how."""

from nutmon.service.campaign.dispersions import QUANTITIES, Campaign, Dispersion, draw, load_dispersions
from nutmon.service.campaign.executor import CampaignStoppedError, campaign_table, run_campaign
from nutmon.service.campaign.runs import apply, nominal_values, run_one
from nutmon.service.campaign.summary import requirements_of, summarise, wilson

__all__ = [
    "QUANTITIES",
    "Campaign",
    "CampaignStoppedError",
    "Dispersion",
    "apply",
    "campaign_table",
    "draw",
    "load_dispersions",
    "nominal_values",
    "requirements_of",
    "run_campaign",
    "run_one",
    "summarise",
    "wilson",
]
