"""Tool synthesis (thesis ch. 3): imagine a tool for a reaching task.

A task image (a green target to reach past blue obstacles, from behind a red boundary) and a tool image
go through a task encoder phi and a 3D tool encoder psi; a classifier sigma predicts whether the tool
solves the task. Imagination moves the tool's latent z_T up sigma's gradient (activation maximisation)
and decodes the mesh with psi'. Modules: ``geometry`` (tools as meshes), ``scenarios`` (task types A-E),
``feasibility`` (the reaching trial), ``render`` (cameras, soft silhouettes), ``dataset``, ``config``,
``model``, ``train``, ``imagine``, ``bench``, ``node``.
"""
