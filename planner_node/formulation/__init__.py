"""NLP formulations: the proposed closed-form-GRF method and the paper's §3.2 references,
sharing the constraint and cost pieces (``constraints/``, ``costs/``) through the
:class:`~planner_node.formulation.transcription.Transcription` interface."""
