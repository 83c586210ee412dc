from setuptools import setup

package_name = 'pneubot_bench'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description=("The paper's experiments on the simulator and the live-graph benchmark (./pneubot bench); "
                 'identify and tune on the simulated joint.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'bench = pneubot_bench.cli:main',
            'identify = pneubot_bench.identify_cli:main',
            'tune = pneubot_bench.tune_cli:main',
        ],
    },
)
