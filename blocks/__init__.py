"""The block library, one module per family.

``MODULES`` lists the modules whose public block classes (``__all__``) the loader's registry offers under their
class names. Modules are imported only when the registry is first used, and a module with heavy imports
(scikit-learn) imports them inside the functions that need them.
"""

MODULES = ("sources", "linear", "nonlinear", "pid", "contact", "force", "grasp", "hand")
