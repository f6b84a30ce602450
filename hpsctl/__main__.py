from hpsctl.commands.entry import main

main()
