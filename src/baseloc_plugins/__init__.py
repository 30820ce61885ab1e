"""The plugins shipped with baseloc; each imports only baseloc_core and its own libraries."""
