py.install_sources(
  '__init__.py',
  '_threads.py',
  subdir: 'pyotm',
)
