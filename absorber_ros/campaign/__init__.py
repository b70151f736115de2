"""Campaigns: thousands of in-process impacts from one YAML spec, on all cores or a Dask cluster.

`load_campaign` validates a spec, `run_campaign` runs it into a results directory (resumable),
`read_results` returns that directory's table (pyarrow; pandas and polars read it directly).
"""

from .runner import run_campaign
from .spec import PASSIVE_TUNED, CampaignError, CampaignSpec, CampaignWarning, load_campaign, parse_spec, strategy_names
from .store import read_results

__all__ = ["PASSIVE_TUNED", "CampaignError", "CampaignSpec", "CampaignWarning", "load_campaign", "parse_spec",
           "read_results", "run_campaign", "strategy_names"]
