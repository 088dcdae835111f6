"""The user study: protocol with simulated participants, tidy tables, questionnaires, statistics and figures."""

from .protocol import Population, run_study, schedule
from .questionnaires import score_tlx
from .tables import CONDITIONS, TableError, read_preferences, read_questionnaires, read_trials

__all__ = [
    "CONDITIONS",
    "Population",
    "TableError",
    "read_preferences",
    "read_questionnaires",
    "read_trials",
    "run_study",
    "schedule",
    "score_tlx",
]
