"""The inference room: the batch predictor, evaluation (ADD(-S), BOP AR), export."""
