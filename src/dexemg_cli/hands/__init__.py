"""Hand models: the human hand and glove skeleton layouts, and the robot hands.

Import the submodule you need (`dexemg_cli.hands.human`, `.skeletons`, `.wave22`, `.robot`;
for vendor URDFs `.imported`, `.proxies`, `.acm`, `.anatomy`, `.mjcf_import`, `.tessellate`);
this package imports nothing heavy on its own.
"""
