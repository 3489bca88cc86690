from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'headneck_analysis'
# The workspace keeps all YAML in its top-level config/ directory; each package installs the
# files it owns into share/<package>/config.
config_dir = os.path.join('..', '..', 'config')

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config',
         glob(os.path.join(config_dir, 'fit*.yaml'))
         + glob(os.path.join(config_dir, 'sweep*.yaml'))),
        ('share/' + package_name + '/config/published_frf',
         glob(os.path.join(config_dir, 'published_frf', '*.csv'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='headneck maintainers',
    maintainer_email='headneck-maintainers@example.com',
    description='ROS-free analysis: experiments, metrics, linearized model, offline '
                'simulator, report, fitting, sickness, sweeps.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'simulate = headneck_analysis.simulator:main',
            'report = headneck_analysis.report:main',
            'fit = headneck_analysis.fit_cli:main',
            'sickness = headneck_analysis.sickness_cli:main',
            'sweep = headneck_analysis.sweep:main',
        ],
    },
)
