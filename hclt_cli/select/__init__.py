"""The selection page of ``hclt track --select``: the server and the page it serves."""
