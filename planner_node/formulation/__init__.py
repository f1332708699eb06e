"""NLP formulations: the proposed closed-form-GRF method and the §3.2 references, sharing
constraint and cost pieces (constraints/, costs/) through the Transcription interface."""
