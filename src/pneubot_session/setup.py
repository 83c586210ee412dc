from setuptools import setup

package_name = 'pneubot_session'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description=('Therapy sessions of pneubot: rosbag2 recorder, session report with plots, replay and '
                 'command-line tools.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'recorder_node = pneubot_session.recorder_node:main',
        ],
    },
)
