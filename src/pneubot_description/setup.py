import glob
import os

from setuptools import setup

package_name = 'pneubot_description'
root = os.path.join('..', '..')


def files(pattern):
    return sorted(p for p in glob.glob(os.path.join(root, pattern)) if os.path.isfile(p))


data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
    ('share/' + package_name + '/urdf', files('urdf/*')),
    ('share/' + package_name + '/config', files('config/*.yaml') + files('config/*.xml')),
]
for sub in ('impedance', 'trajectories'):
    found = files(f'config/{sub}/*.yaml')
    if found:
        data_files.append((f'share/{package_name}/config/{sub}', found))

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    data_files=data_files,
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneubot team',
    maintainer_email='team@pneubot.org',
    description='Robot model of pneubot: URDF, kinematics, Jacobian, gravity, cylinder linkage.',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={'console_scripts': []},
)
