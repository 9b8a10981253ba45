# The pure-Python part of the package: every file under pyotm/ except this one.
install_subdir('.', install_dir: py.get_install_dir() / 'pyotm', exclude_files: ['meson.build'])
