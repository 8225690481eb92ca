from sphlab.launch import command

command()
