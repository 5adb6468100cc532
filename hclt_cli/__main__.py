from hclt_cli.entry import main

main()
