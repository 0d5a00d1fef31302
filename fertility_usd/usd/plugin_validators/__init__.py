"""The python USD plugin that provides fertility-usd's validators.

USD's plug system imports this module (the plugin ``Name`` in the ``plugInfo.json`` beside it)
when a validator declared there is first requested from ``UsdValidation.ValidationRegistry()``;
importing it registers the implementations from :mod:`fertility_usd.usd.validators`.
"""

from fertility_usd.usd.validators import register_validators

register_validators()
